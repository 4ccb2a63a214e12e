"""Plain-Python physics and control laws of the walk-assist system (no FMI here).

Modules in this package use only relative imports, numpy and scipy: the FMU build
vendors this package into each FMU under a unique name, so the FMUs run from the
``.fmu`` file alone and never collide with each other or with an installed copy.
"""
