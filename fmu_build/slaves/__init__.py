"""The FMU classes: one module per FMU, ``<name>.py`` -> ``<name>.fmu``.

Each module (except the helper :mod:`.base`) defines exactly one subclass of
:class:`~walkassist.fmu_build.slaves.base.SlaveBase`; ``walkassist build`` finds and
builds every one of them. Modules here use relative imports only: they are vendored into
each FMU together with ``walkassist/errors.py`` and ``models/``.
"""
