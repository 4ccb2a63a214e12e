"""The importer: an FMU in, an instantiated :class:`~walkassist.cosim.fmi.slave.Slave` out
(libcosim's ``fmi::importer``), through the binding of the FMU's FMI version."""

from __future__ import annotations

import os
from pathlib import Path

from .description import FMIVersion, Implementation, SlaveDescription, describe_fmu
from .fmi2 import FMI2ModelExchange, FMI2Slave
from .fmi3 import FMI3ModelExchange, FMI3Slave
from .slave import FMUSlave
from .solvers import SolverSpec

__all__ = ["BINDINGS", "binding", "load_slave"]

#: The binding of each FMI version and interface.
BINDINGS: dict[tuple[str, Implementation], type[FMUSlave]] = {
    (FMIVersion.FMI2, Implementation.CO_SIMULATION): FMI2Slave,
    (FMIVersion.FMI3, Implementation.CO_SIMULATION): FMI3Slave,
    (FMIVersion.FMI2, Implementation.MODEL_EXCHANGE): FMI2ModelExchange,
    (FMIVersion.FMI3, Implementation.MODEL_EXCHANGE): FMI3ModelExchange,
}


def binding(description: SlaveDescription) -> type[FMUSlave]:
    """The binding class of an FMU's version and of the interface in use."""
    return BINDINGS[description.fmi_version, description.implementation]


def load_slave(name: str, path: str | os.PathLike | SlaveDescription, *,
               unpack_dir: str, solver: SolverSpec | None = None) -> FMUSlave:
    """Describe, check and instantiate an FMU.

    Parameters
    ----------
    name : str
        Instance name.
    path : path-like or SlaveDescription
        A path is described with the interface the FMU prefers (co-simulation).
    unpack_dir : str
        Folder to unpack into (one per instance).
    solver : SolverSpec, optional
        Model Exchange: how the master integrates it (default CVODE).

    Returns
    -------
    FMUSlave
        Instantiated; the caller owns it (``with`` or :meth:`~.slave.Slave.close`).
    """
    desc = path if isinstance(path, SlaveDescription) else describe_fmu(path, component=name)
    Path(unpack_dir).mkdir(parents=True, exist_ok=True)
    cls = binding(desc)
    slave = cls(name, desc, unpack_dir, solver=solver) if desc.model_exchange \
        else cls(name, desc, unpack_dir)
    try:
        slave.instantiate()
    except BaseException:
        slave.close()
        raise
    return slave
