"""What the master knows of an FMU before loading it: its modelDescription, checked.

:func:`describe_fmu` reads an FMI 2.0 or 3.0 FMU's modelDescription (through fmpy's
reader; no binary is loaded, no FMI function called) into plain frozen dataclasses,
:class:`SlaveDescription` and :class:`SlaveVariable`, for the interface the master will
use (:class:`Implementation`: co-simulation where the FMU has it, else Model Exchange,
unless one is asked for). The bindings (:mod:`.fmi2`, :mod:`.fmi3`) instantiate from it.
"""

from __future__ import annotations

import math
import os
import platform
import sys
import zipfile
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Mapping
from xml.etree import ElementTree

from fmpy.model_description import read_model_description

from ...errors import FMUError
from ..observer import VariableInfo

__all__ = [
    "FMIVersion",
    "Implementation",
    "INTEGER_RANGES",
    "SlaveVariable",
    "SlaveDescription",
    "describe_fmu",
    "platform_binary",
]

#: Each variable type's kind: the FMI 2.0 name the observers and the SSP use ("Real" for
#: FMI 3.0's ``Float32`` and ``Float64``, "Integer" for ``Int8`` ... ``UInt64``).
_TYPE_FOLD = {
    "Real": "Real", "Float64": "Real", "Float32": "Real",
    "Integer": "Integer", "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer",
    "UInt16": "Integer", "Int32": "Integer", "UInt32": "Integer", "Int64": "Integer",
    "UInt64": "Integer",
    "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration",
    "Binary": "Binary",
}

#: The range of each integer type (FMI 2.0 ``Integer`` and ``Enumeration`` are 32 bits,
#: FMI 3.0 ``Enumeration`` 64 bits).
INTEGER_RANGES = {
    "Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1),
    "Int16": (-2**15, 2**15 - 1), "UInt16": (0, 2**16 - 1),
    "Int32": (-2**31, 2**31 - 1), "UInt32": (0, 2**32 - 1),
    "Int64": (-2**63, 2**63 - 1), "UInt64": (0, 2**64 - 1),
    "Integer": (-2**31, 2**31 - 1),
}


#: The attributes of a base unit (FMI's ``BaseUnit``, SSP's ``ssc:BaseUnit``).
_BASE_UNIT = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")


class FMIVersion:
    """The FMI versions the master loads."""

    FMI2 = "2.0"
    FMI3 = "3.0"


class Implementation(StrEnum):
    """The FMI interface a component runs through: SSP's ``implementation`` attribute of
    an ``ssd:Component`` (and ``--implementation COMP=me|cs``)."""

    ANY = "any"
    CO_SIMULATION = "CoSimulation"
    MODEL_EXCHANGE = "ModelExchange"

    @classmethod
    def parse(cls, text: str) -> "Implementation":
        """``any``, ``CoSimulation``/``cs``, ``ModelExchange``/``me`` (any case).

        Raises
        ------
        ValueError
            For any other text.
        """
        key = text.strip().lower()
        for item, short in ((cls.ANY, "any"), (cls.CO_SIMULATION, "cs"),
                            (cls.MODEL_EXCHANGE, "me")):
            if key in (item.value.lower(), short):
                return item
        raise ValueError(f"{text!r} is not one of any, ModelExchange (me), CoSimulation (cs)")


@dataclass(frozen=True)
class SlaveVariable:
    """A variable of an FMU, as the master needs it.

    Attributes
    ----------
    name : str
    value_reference : int
    type : str
        The type's kind: ``"Real"``, ``"Integer"``, ``"Boolean"``, ``"String"``,
        ``"Enumeration"``, ``"Binary"`` (FMI 3.0 ``Float32``/``Float64`` are
        ``"Real"``, ``Int8`` ... ``UInt64`` ``"Integer"``).
    fmi_type : str
        Type as declared (e.g. ``"Float32"`` in FMI 3.0); the binding reads and writes
        the variable with this type's own calls.
    causality, variability : str
    unit : str or None
    description : str or None
    start : str or None
        Start value as written in the modelDescription.
    dependencies : tuple of str or None
        For outputs: the names of the variables the output depends on directly
        (ModelStructure). ``None`` when the FMU does not declare them, which FMI reads
        as "depends on every input".
    shape : tuple of int
        FMI 3.0 arrays: the size of each dimension (``<Dimension start>``, or the
        start value of the structural parameter it names); ``()`` for a scalar.
    min, max : str or None
        The declared bounds (of the variable, else of its declared type), as written.
    """

    name: str
    value_reference: int
    type: str
    fmi_type: str
    causality: str
    variability: str
    unit: str | None = None
    description: str | None = None
    start: str | None = None
    dependencies: tuple[str, ...] | None = None
    shape: tuple[int, ...] = ()
    min: str | None = None
    max: str | None = None

    @property
    def size(self) -> int:
        """Number of values (1 for a scalar, the product of :attr:`shape` for an array)."""
        return math.prod(self.shape)

    def info(self) -> VariableInfo:
        """The observer-facing :class:`~walkassist.cosim.observer.VariableInfo`."""
        return VariableInfo(name=self.name, type=self.type, causality=self.causality,
                            variability=self.variability, unit=self.unit,
                            description=self.description, start=self.start,
                            fmi_type=self.fmi_type, shape=self.shape)


@dataclass(frozen=True)
class SlaveDescription:
    """What the master knows of an FMU before loading it (from its modelDescription).

    Attributes
    ----------
    path : str
    fmi_version : str
        ``"2.0"`` or ``"3.0"``.
    model_name, guid, generation_tool : str
    model_identifier : str
        Of the interface in use.
    can_get_and_set_state : bool
        Of the interface in use.
    variables : tuple of SlaveVariable
        In modelDescription order.
    units : Mapping[str, Mapping[str, float]]
        The ``UnitDefinitions``: unit name -> its base unit (``kg``, ``m``, ``s``, ``A``,
        ``K``, ``mol``, ``cd``, ``rad`` exponents, ``factor``, ``offset``; the SSP
        ``ssc:BaseUnit`` attributes).
    implementation : Implementation
        The interface the master uses: ``CO_SIMULATION`` or ``MODEL_EXCHANGE``.
    interfaces : tuple of Implementation
        Those the FMU has.
    n_states, n_event_indicators : int
        Model Exchange: the numbers of continuous states and event indicators the
        modelDescription declares (FMI 3.0 arrays counted by their sizes).
    needs_completed_integrator_step : bool
        Model Exchange: whether ``completedIntegratorStep`` must be called after every
        accepted solver step.
    can_serialize_state : bool
        ``canSerializeFMUstate`` (and ``canGetAndSetFMUstate``): a saved state can be
        turned into bytes and back (checkpoints).
    """

    path: str
    fmi_version: str
    model_name: str
    guid: str
    generation_tool: str
    model_identifier: str
    can_get_and_set_state: bool
    variables: tuple[SlaveVariable, ...]
    units: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    implementation: Implementation = Implementation.CO_SIMULATION
    interfaces: tuple[Implementation, ...] = (Implementation.CO_SIMULATION,)
    n_states: int = 0
    n_event_indicators: int = 0
    needs_completed_integrator_step: bool = False
    can_serialize_state: bool = False

    @property
    def model_exchange(self) -> bool:
        """Whether the master integrates this FMU (Model Exchange)."""
        return self.implementation is Implementation.MODEL_EXCHANGE

    def variable(self, name: str) -> SlaveVariable | None:
        """The variable called ``name``, or ``None``."""
        for v in self.variables:
            if v.name == name:
                return v
        return None

    def by_causality(self, *causalities: str) -> tuple[SlaveVariable, ...]:
        """The variables whose causality is one of ``causalities``."""
        return tuple(v for v in self.variables if v.causality in causalities)


def _platform_dir(fmi_version: str) -> str:
    if fmi_version.startswith("3"):
        machine = "x86_64" if sys.maxsize > 2**32 else "x86"
        system = {"linux": "linux", "darwin": "darwin", "win32": "windows"}.get(
            sys.platform, sys.platform)
        arch = platform.machine().lower()
        if arch in ("amd64", "x86_64"):
            machine = "x86_64"
        elif arch in ("arm64", "aarch64"):
            machine = "aarch64"
        return f"{machine}-{system}"
    bits = "64" if sys.maxsize > 2**32 else "32"
    system = {"linux": "linux", "darwin": "darwin", "win32": "win"}.get(
        sys.platform, sys.platform)
    return f"{system}{bits}"


def platform_binary(fmi_version: str, model_identifier: str) -> str:
    """Archive path of the shared library this platform needs, e.g.
    ``binaries/linux64/walker.so``."""
    ext = {"win32": ".dll", "darwin": ".dylib"}.get(sys.platform, ".so")
    return f"binaries/{_platform_dir(fmi_version)}/{model_identifier}{ext}"


def describe_fmu(path: str | os.PathLike, *, component: str | None = None,
                 implementation: Implementation | str = Implementation.ANY) -> SlaveDescription:
    """Read and check an FMU's modelDescription without loading its binary.

    Checks that the file exists and is a ZIP archive, that it is an FMI 2.0 or 3.0 FMU
    with the interface asked for (co-simulation or Model Exchange) and that it carries a
    binary of that interface for this platform.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file (or an unpacked FMU folder).
    component : str, optional
        Instance name, used in error messages.
    implementation : Implementation, optional
        The interface to use; ``ANY`` (default): co-simulation where the FMU has it,
        else Model Exchange.

    Raises
    ------
    FMUError
        Naming the file and the component.
    """
    path = str(path)
    ctx = dict(path=path, component=component)
    if not os.path.exists(path):
        raise FMUError("FMU not found", **ctx)
    if os.path.isdir(path):
        names = set()
        for root, _dirs, files in os.walk(path):
            for f in files:
                names.add(os.path.relpath(os.path.join(root, f), path).replace(os.sep, "/"))
    else:
        if not zipfile.is_zipfile(path):
            raise FMUError("not an FMU: the file is not a ZIP archive", **ctx)
        try:
            with zipfile.ZipFile(path) as zf:
                names = set(zf.namelist())
        except (zipfile.BadZipFile, OSError) as err:
            raise FMUError(f"not an FMU: unreadable ZIP archive ({err})", **ctx) from err
    if "modelDescription.xml" not in names:
        raise FMUError("not an FMU: no modelDescription.xml in the archive", **ctx)
    version = _declared_fmi_version(path)
    if version is not None and not (version.startswith("2") or version.startswith("3")):
        raise FMUError(f"FMI version {version} is not supported (2.0 and 3.0 are)", **ctx)
    try:
        md = read_model_description(path, validate=False)
    except Exception as err:  # fmpy raises plain Exception/ValidationError/XML errors
        raise FMUError(f"unreadable modelDescription.xml ({err})", **ctx) from err
    version = str(md.fmiVersion)
    if version.startswith("2"):
        version = FMIVersion.FMI2
    elif version.startswith("3"):
        version = FMIVersion.FMI3
    else:
        raise FMUError(f"FMI version {md.fmiVersion} is not supported (2.0 and 3.0 are)",
                       **ctx)
    interfaces = tuple(i for i, kind in ((Implementation.CO_SIMULATION, md.coSimulation),
                                         (Implementation.MODEL_EXCHANGE, md.modelExchange))
                       if kind is not None)
    wanted = Implementation(implementation)
    if wanted is Implementation.ANY:
        if not interfaces:
            kinds = ["scheduled execution"] if md.scheduledExecution else []
            raise FMUError("neither a co-simulation nor a Model Exchange FMU (it supports "
                           f"{' and '.join(kinds) or 'no interface'})", **ctx)
        wanted = interfaces[0]
    elif wanted not in interfaces:
        raise FMUError(f"implementation {wanted.value} asked for, but the FMU has "
                       + (" and ".join(i.value for i in interfaces) or "no such interface")
                       + " only", **ctx)
    kind = md.coSimulation if wanted is Implementation.CO_SIMULATION else md.modelExchange
    ident = kind.modelIdentifier
    binary = platform_binary(version, ident)
    if binary not in names:
        have = sorted(n for n in names if n.startswith("binaries/") and not n.endswith("/"))
        raise FMUError(f"no binary for this platform: {binary} is missing"
                       f" (the FMU has {', '.join(have) or 'no binaries'})", **ctx)
    variables = []
    deps: dict[int, tuple[str, ...] | None] = {}
    for unknown in md.outputs:
        if unknown.variable is None:
            continue
        d = unknown.dependencies
        deps[id(unknown.variable)] = None if d is None else tuple(x.name for x in d)
    clocked = [v.name for v in md.modelVariables if v.type == "Clock" or v.clocks]
    if clocked:
        raise FMUError("clocks are not supported (the master steps FMUs without clocks "
                       "or scheduled execution); clocked variables: "
                       + ", ".join(clocked[:5]) + (" ..." if len(clocked) > 5 else ""), **ctx)
    for v in md.modelVariables:
        declared = v.declaredType
        variables.append(SlaveVariable(
            name=v.name, value_reference=int(v.valueReference),
            type=_TYPE_FOLD.get(v.type, v.type), fmi_type=v.type,
            causality=v.causality or "local", variability=v.variability or "continuous",
            unit=v.unit or (declared.unit if declared is not None
                            and getattr(declared, "unit", None) else None),
            description=v.description, start=v.start,
            dependencies=deps.get(id(v), None) if v.causality == "output" else None,
            shape=tuple(getattr(v, "shape", None) or ()),
            min=v.min if v.min is not None else getattr(declared, "min", None),
            max=v.max if v.max is not None else getattr(declared, "max", None),
        ))
    return SlaveDescription(
        path=path, fmi_version=version, model_name=md.modelName or ident,
        guid=(md.guid if version == FMIVersion.FMI2 else md.instantiationToken) or "",
        generation_tool=md.generationTool or "", model_identifier=ident,
        can_get_and_set_state=bool(kind.canGetAndSetFMUstate),
        can_serialize_state=bool(kind.canGetAndSetFMUstate
                                 and kind.canSerializeFMUstate),
        variables=tuple(variables),
        units={u.name: {k: getattr(u.baseUnit, k) for k in _BASE_UNIT}
               for u in md.unitDefinitions if u.baseUnit is not None},
        implementation=wanted, interfaces=interfaces,
        n_states=int(md.numberOfContinuousStates or 0),
        n_event_indicators=int(md.numberOfEventIndicators or 0),
        needs_completed_integrator_step=bool(
            getattr(kind, "needsCompletedIntegratorStep", False))
        if wanted is Implementation.MODEL_EXCHANGE else False,
    )


def _declared_fmi_version(path: str) -> str | None:
    """The ``fmiVersion`` attribute of the modelDescription (``None`` if unreadable)."""
    try:
        if os.path.isdir(path):
            root = ElementTree.parse(os.path.join(path, "modelDescription.xml")).getroot()
        else:
            with zipfile.ZipFile(path) as zf:
                root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    except (ElementTree.ParseError, OSError, KeyError, zipfile.BadZipFile):
        return None
    return root.get("fmiVersion")
