"""Data, not code: the shipped SSP sources (a package only so that setuptools installs it)."""
