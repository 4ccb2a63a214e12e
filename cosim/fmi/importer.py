"""The importer: an FMU in, an instantiated :class:`~walkassist.cosim.fmi.slave.Slave` out
(libcosim's ``fmi::importer``), through the binding of the FMU's FMI version."""

from __future__ import annotations

import os
from pathlib import Path

from .description import FMIVersion, SlaveDescription, describe_fmu
from .fmi2 import FMI2Slave
from .fmi3 import FMI3Slave
from .slave import FMUSlave

__all__ = ["BINDINGS", "load_slave"]

#: The binding of each FMI version.
BINDINGS: dict[str, type[FMUSlave]] = {FMIVersion.FMI2: FMI2Slave, FMIVersion.FMI3: FMI3Slave}


def load_slave(name: str, path: str | os.PathLike | SlaveDescription, *,
               unpack_dir: str) -> FMUSlave:
    """Describe, check and instantiate an FMU.

    Parameters
    ----------
    name : str
        Instance name.
    path : path-like or SlaveDescription
    unpack_dir : str
        Folder to unpack into (one per instance).

    Returns
    -------
    FMUSlave
        Instantiated; the caller owns it (``with`` or :meth:`~.slave.Slave.close`).
    """
    desc = path if isinstance(path, SlaveDescription) else describe_fmu(path, component=name)
    Path(unpack_dir).mkdir(parents=True, exist_ok=True)
    slave = BINDINGS[desc.fmi_version](name, desc, unpack_dir)
    try:
        slave.instantiate()
    except BaseException:
        slave.close()
        raise
    return slave
