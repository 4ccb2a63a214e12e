"""``python -m walkassist``: the ``walkassist`` command (:func:`walkassist.cli.main`)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
