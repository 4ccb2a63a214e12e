"""Systems: SSP 1.0 system structure descriptions read into frozen dataclasses.

:func:`read_system` reads an ``.ssp`` archive, an unpacked SSP folder or a bare
``.ssd`` file (SystemStructure.ssd with components, connectors, connections and
parameter bindings, inline or to ``.ssv`` parameter sets) into a :class:`System`.
:func:`check_system` checks a system against its FMUs' modelDescriptions before the
first step; both gather every problem into one
:class:`~walkassist.errors.SystemStructureError` naming ``component.variable`` and the
file. :func:`write_ssp` writes a system (or a scenario of it) back as SSP 1.0.

The master's own settings (step size, algorithm, stop signal, step multiples) travel
in ``org.walkassist.cosim`` annotations that other SSP tools ignore (see
``docs/architecture.md``).
"""

from __future__ import annotations

import atexit
import math
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Mapping
from xml.etree import ElementTree as ET

from ..errors import ConfigurationError, FMUError, ParameterError, SystemStructureError
from .description import INTEGER_RANGES

__all__ = [
    "NS",
    "ANNOTATION_TYPE",
    "VariableId",
    "Connector",
    "Connection",
    "ParameterValue",
    "Component",
    "System",
    "read_system",
    "read_parameter_set",
    "check_system",
    "write_ssd",
    "write_parameter_set",
    "write_ssp",
    "parse_value",
    "connection_problem",
    "bounds_problems",
    "check_bounds",
    "units_compatible",
    "unit_conversion",
    "base_unit",
    "connection_conversions",
    "system_units",
]

#: XML namespaces of SSP 1.0, and walkassist's annotation namespace.
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "wa": "urn:walkassist:cosim:1",
}
#: ``type`` of the ``ssc:Annotation`` elements holding walkassist's settings.
ANNOTATION_TYPE = "org.walkassist.cosim"
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")

for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


@dataclass(frozen=True, order=True)
class VariableId:
    """A variable of a component: ``component.variable``."""

    component: str
    variable: str

    def __str__(self) -> str:
        return f"{self.component}.{self.variable}"

    @classmethod
    def parse(cls, text: str) -> "VariableId":
        """``"walker.x"`` -> ``VariableId("walker", "x")`` (split at the first dot)."""
        comp, sep, var = text.partition(".")
        if not sep or not comp or not var:
            raise ConfigurationError(f"expected component.variable, got {text!r}")
        return cls(comp, var)


@dataclass(frozen=True)
class Connector:
    """A connector of a component as the SSD declares it.

    Attributes
    ----------
    name : str
    kind : str
        ``"input"``, ``"output"``, ``"parameter"``, ``"calculatedParameter"``,
        ``"inout"``.
    type : str or None
        ``"Real"``, ``"Integer"``, ``"Boolean"``, ``"String"``, ``"Enumeration"``, or
        ``None`` when the SSD leaves it to the FMU.
    unit : str or None
    """

    name: str
    kind: str
    type: str | None = None
    unit: str | None = None


@dataclass(frozen=True)
class Connection:
    """A connection from an output (``start``) to an input (``end``)."""

    start: VariableId
    end: VariableId

    def __str__(self) -> str:
        return f"{self.start} -> {self.end}"


@dataclass(frozen=True)
class ParameterValue:
    """A value applied to a variable before initialisation.

    Attributes
    ----------
    target : VariableId
    type : str
        SSP type of the value element (``"Real"``, ...).
    value : object
        ``float``, ``int``, ``bool`` or ``str``.
    unit : str or None
    source : str
        The file the value comes from (for messages).
    """

    target: VariableId
    type: str
    value: Any
    unit: str | None = None
    source: str = ""


@dataclass(frozen=True)
class Component:
    """A component (FMU instance) of a system.

    Attributes
    ----------
    name : str
    source : str
        Path of the FMU (resolved against the SSD's folder).
    connectors : tuple of Connector
    step_multiple : int
        The component steps every ``step_multiple`` communication steps (multirate).
    isolated : bool
        Its FMU runs in a worker process of its own (:mod:`.isolation`).
    step_timeout : float or None
        [s] of wall time an FMI call of it may take (isolated components only).
    """

    name: str
    source: str
    connectors: tuple[Connector, ...] = ()
    step_multiple: int = 1
    isolated: bool = False
    step_timeout: float | None = None

    def connector(self, name: str) -> Connector | None:
        """The connector called ``name``, or ``None``."""
        for c in self.connectors:
            if c.name == name:
                return c
        return None


@dataclass(frozen=True)
class System:
    """A system of FMU components, their connections and parameter values.

    Attributes
    ----------
    name : str
    path : str
        The file or folder it was read from.
    components : tuple of Component
    connections : tuple of Connection
    parameters : tuple of ParameterValue
        In application order (a later value for the same variable wins).
    start_time : float
        [s]
    stop_time : float or None
        [s]
    step_size : float
        Communication step [s].
    algorithm : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    stop_signal : VariableId or None
        A Boolean output that ends the run when it turns true.
    units : Mapping[str, dict]
        Unit definitions of the SSD (name -> base-unit exponents and factor).
    scenario_text : str or None
        A scenario (manipulators and timed events) as TOML text, carried in the
        annotation ``<wa:Scenario>`` of ``ssd:DefaultExperiment``
        (:func:`walkassist.cosim.scenario.system_scenario` reads it).
    """

    name: str
    path: str
    components: tuple[Component, ...]
    connections: tuple[Connection, ...] = ()
    parameters: tuple[ParameterValue, ...] = ()
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float = 0.01
    algorithm: str = "gauss-seidel"
    stop_signal: VariableId | None = None
    units: Mapping[str, dict] = field(default_factory=dict)
    scenario_text: str | None = None

    def component(self, name: str) -> Component | None:
        """The component called ``name``, or ``None``."""
        for c in self.components:
            if c.name == name:
                return c
        return None

    def parameter_map(self) -> dict[VariableId, ParameterValue]:
        """The effective parameter values (later ones win)."""
        out: dict[VariableId, ParameterValue] = {}
        for p in self.parameters:
            out[p.target] = p
        return out

    def with_parameters(self, values: Iterable[ParameterValue]) -> "System":
        """A copy with ``values`` appended (they win over the existing ones)."""
        return replace(self, parameters=self.parameters + tuple(values))


# ---------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------

_FLOAT_TYPES = frozenset(("Real", "Float32", "Float64"))
_INTEGER_TYPES = frozenset(("Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16",
                            "Int32", "UInt32", "Int64", "UInt64"))


def parse_value(type_: str, text: Any, *, where: str = "", shape: tuple[int, ...] = ()) -> Any:
    """Convert ``text`` to the Python value of SSP/FMI type ``type_``.

    Parameters
    ----------
    type_ : str
        An SSP/FMI 2.0 type (``"Real"``, ``"Integer"``, ...) or an FMI 3.0 one
        (``"Float32"``, ``"UInt64"``, ``"Binary"``, ...).
    text : str or value
        Binary values as hexadecimal text (or ``bytes``).
    shape : tuple of int, optional
        An array's: ``text`` is then its values separated by blanks or commas (or a
        sequence), row-major; the result a list.

    Raises
    ------
    ConfigurationError
        When ``text`` is not a value of that type (or not as many as the shape holds).
    """
    if shape:
        items = text.replace(",", " ").split() if isinstance(text, str) else list(text)
        n = math.prod(shape)
        if len(items) != n:
            raise ConfigurationError(f"{where}{len(items)} values for an array of shape "
                                     f"{'x'.join(map(str, shape))} ({n} values)")
        return [parse_value(type_, x, where=where) for x in items]
    if type_ == "Binary":
        if isinstance(text, (bytes, bytearray)):
            return bytes(text)
        try:
            return bytes.fromhex(str(text).strip())
        except ValueError:
            raise ConfigurationError(f"{where}{text!r} is not a Binary value "
                                     "(hexadecimal digits)") from None
    if not isinstance(text, str):
        if type_ in _FLOAT_TYPES and isinstance(text, (int, float)) and not isinstance(text, bool):
            return float(text)
        if type_ in _INTEGER_TYPES and isinstance(text, int) and not isinstance(text, bool):
            return int(text)
        if type_ in _INTEGER_TYPES and isinstance(text, float) and text.is_integer():
            return int(text)
        if type_ == "Boolean" and isinstance(text, (bool, int)):
            return bool(text)
        if type_ == "String":
            return str(text)
        raise ConfigurationError(f"{where}{text!r} is not a {type_} value")
    s = text.strip()
    try:
        if type_ in _FLOAT_TYPES:
            return float(s)
        if type_ in _INTEGER_TYPES:
            return int(s)
    except ValueError:
        raise ConfigurationError(f"{where}{text!r} is not a {type_} value") from None
    if type_ == "Boolean":
        if s.lower() in ("true", "1"):
            return True
        if s.lower() in ("false", "0"):
            return False
        raise ConfigurationError(f"{where}{text!r} is not a Boolean value (true/false)")
    return text


#: FMI 2.0 type names as the FMI 3.0 type that holds the same values.
_AS_FMI3 = {"Real": "Float64", "Integer": "Int32"}


def connection_problem(start: Any, end: Any, *, labels: tuple[str, str] | None = None
                       ) -> str | None:
    """Why the variable ``start`` cannot drive ``end`` (both ``SlaveVariable``), or
    None; the text names them by ``labels`` (default: their names).

    The types must match (FMI 2.0 ``Real`` is FMI 3.0 ``Float64``, ``Integer`` is
    ``Int32``), except that ``Float32`` and ``Float64`` connect both ways (converted:
    a ``Float64`` value rounded to the nearest ``Float32``); arrays connect whole, to an
    array of the same shape."""
    a, b = labels or (start.name, end.name)
    ts, te = _AS_FMI3.get(start.fmi_type, start.fmi_type), _AS_FMI3.get(end.fmi_type, end.fmi_type)
    if ts != te and not {ts, te} <= {"Float32", "Float64"}:
        return f"type mismatch: {a} is {start.fmi_type}, {b} is {end.fmi_type}"
    if tuple(start.shape) != tuple(end.shape):
        def shape(v):
            return "a scalar" if not v.shape else "of shape " + "x".join(map(str, v.shape))
        return f"shape mismatch: {a} is {shape(start)}, {b} is {shape(end)}"
    return None


def _parse_xml(path: Path, problems: list[str]) -> ET.Element | None:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as err:
        problems.append(f"{path.name}: not well-formed XML ({err})")
    except OSError as err:
        problems.append(f"{path}: cannot read ({err.strerror})")
    return None


def read_parameter_set(path: str | os.PathLike, *, prefix: str = "",
                       component: str | None = None) -> tuple[ParameterValue, ...]:
    """Read an SSP 1.0 ``.ssv`` parameter set.

    Parameters
    ----------
    path : path-like
    prefix : str, optional
        Prepended to every parameter name (SSP ``ParameterBinding/@prefix``).
    component : str, optional
        When the binding belongs to a component, the names are that component's
        variables; otherwise they are ``component.variable``.

    Raises
    ------
    SystemStructureError
        Listing every problem of the file.
    """
    problems: list[str] = []
    path = Path(path)
    root = _parse_xml(path, problems)
    values = _parameter_values(root, path, prefix, component, problems) if root is not None else ()
    if problems:
        raise SystemStructureError("invalid parameter set", path=str(path), problems=problems)
    return values


def _parameter_values(root: ET.Element, path: Path, prefix: str, component: str | None,
                      problems: list[str], mapping: Mapping[str, tuple[str, Any]] | None = None
                      ) -> tuple[ParameterValue, ...]:
    if root.tag != _q("ssv", "ParameterSet"):
        problems.append(f"{path.name}: root element is {root.tag}, expected ssv:ParameterSet")
        return ()
    out = []
    mapping = mapping or {}
    for p in root.iterfind("ssv:Parameters/ssv:Parameter", NS):
        mapped, transform = mapping.get(p.get("name") or "", (None, None))
        name = mapped if mapped is not None else prefix + (p.get("name") or "")
        if not p.get("name"):
            problems.append(f"{path.name}: a Parameter has no name")
            continue
        typed = [c for c in p if c.tag.split("}")[-1] in _TYPES]
        if len(typed) != 1:
            problems.append(f"{path.name}: parameter {name} needs exactly one value element")
            continue
        t = typed[0].tag.split("}")[-1]
        if t == "Binary":
            problems.append(f"{path.name}: parameter {name}: Binary values are not supported")
            continue
        raw = typed[0].get("value")
        if raw is None:
            problems.append(f"{path.name}: parameter {name} has no value")
            continue
        if component is not None:
            target = VariableId(component, name)
        else:
            comp, sep, var = name.partition(".")
            if not sep:
                problems.append(f"{path.name}: parameter {name} is not component.variable")
                continue
            target = VariableId(comp, var)
        try:
            value = parse_value(t, raw)
            if transform is not None:
                value = parse_value(t, transform(value))
        except ConfigurationError as err:
            problems.append(f"{path.name}: parameter {target}: {err.message}")
            continue
        out.append(ParameterValue(target, t, value, typed[0].get("unit"), str(path)))
    return tuple(out)


def _mapping(binding: ET.Element, base: Path, where: str, problems: list[str]
             ) -> dict[str, tuple[str, Any]]:
    """The entries of a ParameterBinding's ``ssd:ParameterMapping`` (an ``.ssm`` file
    named by ``source``, or inline): parameter name in the source -> (name of the target
    variable, transformation of the value or None)."""
    pm = binding.find("ssd:ParameterMapping", NS)
    if pm is None:
        return {}
    src = pm.get("source")
    if src:
        path = (base / src).resolve()
        if not path.exists():
            problems.append(f"{where}: parameter mapping {src} not found")
            return {}
        root, name = _parse_xml(path, problems), path.name
    else:
        root, name = pm.find("ssm:ParameterMapping", NS), where
        if root is None:
            problems.append(f"{where}: a ParameterMapping has neither source nor entries")
            return {}
    if root is None:
        return {}
    if root.tag != _q("ssm", "ParameterMapping"):
        problems.append(f"{name}: root element is {root.tag}, expected ssm:ParameterMapping")
        return {}
    out: dict[str, tuple[str, Any]] = {}
    for e in root.iterfind("ssm:MappingEntry", NS):
        source, target = e.get("source"), e.get("target")
        if not source or not target:
            problems.append(f"{name}: a MappingEntry needs a source and a target")
            continue
        out[source] = (target, _transformation(e, name, problems))
    return out


def _transformation(entry: ET.Element, where: str, problems: list[str]):
    """The value transformation of a MappingEntry (SSP 1.0 ``ssc:LinearTransformation``
    ``factor * x + offset``, ``ssc:BooleanMappingTransformation``,
    ``ssc:IntegerMappingTransformation``, ``ssc:EnumerationMappingTransformation``: a
    table of ``MapEntry source -> target``), or None."""
    lin = entry.find("ssc:LinearTransformation", NS)
    if lin is not None:
        try:
            factor, offset = float(lin.get("factor", 1)), float(lin.get("offset", 0))
        except ValueError:
            problems.append(f"{where}: {entry.get('source')}: bad LinearTransformation")
            return None
        return _Linear(factor, offset)
    for tag, kind in (("BooleanMappingTransformation", "Boolean"),
                      ("IntegerMappingTransformation", "Integer"),
                      ("EnumerationMappingTransformation", "Enumeration")):
        t = entry.find(f"ssc:{tag}", NS)
        if t is not None:
            table = {}
            for m in t.iterfind("ssc:MapEntry", NS):
                try:
                    key = m.get("source") if kind == "Enumeration" else \
                        parse_value(kind if kind != "Enumeration" else "Integer", m.get("source"))
                    table[key] = parse_value("Boolean" if kind == "Boolean" else "Integer",
                                             m.get("target"))
                except (ConfigurationError, TypeError):
                    problems.append(f"{where}: {entry.get('source')}: bad MapEntry in {tag}")
            return _Table(table)
    return None


@dataclass(frozen=True)
class _Linear:
    factor: float
    offset: float

    def __call__(self, value: Any) -> Any:
        return self.factor * float(value) + self.offset


@dataclass(frozen=True)
class _Table:
    table: Mapping[Any, Any]

    def __call__(self, value: Any) -> Any:
        return self.table.get(value, value)


def _annotation(elem: ET.Element, tag: str) -> ET.Element | None:
    annotations = list(elem.iterfind("ssd:Annotations/ssc:Annotation", NS)) + \
        list(elem.iterfind("ssc:Annotations/ssc:Annotation", NS))  # tolerate ssc:Annotations
    for a in annotations:
        if a.get("type") == ANNOTATION_TYPE:
            found = a.find(f"wa:{tag}", NS)
            if found is not None:
                return found
    return None


def _read_isolation(component: ET.Element, where: str,
                    problems: list[str]) -> tuple[bool, float | None]:
    """``<wa:Isolation stepTimeout="2"/>`` of an ``ssd:Component``: (isolated, timeout)."""
    iso = _annotation(component, "Isolation")
    if iso is None:
        return False, None
    text = iso.get("stepTimeout")
    if text is None:
        return True, None
    try:
        timeout = float(text)
        if not timeout > 0:
            raise ValueError
    except ValueError:
        problems.append(f"{where}: step timeout {text!r} is not a positive number of seconds")
        return True, None
    return True, timeout


def _bindings(elem: ET.Element, base: Path, component: str | None, where: str,
              problems: list[str]) -> list[ParameterValue]:
    out: list[ParameterValue] = []
    for b in elem.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        prefix = b.get("prefix", "")
        src = b.get("source")
        mapping = _mapping(b, base, where, problems)
        if src:
            p = (base / src).resolve()
            if not p.exists():
                problems.append(f"{where}: parameter set {src} not found")
                continue
            root = _parse_xml(p, problems)
            if root is not None:
                out.extend(_parameter_values(root, p, prefix, component, problems, mapping))
        else:
            inline = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            if inline is None:
                problems.append(f"{where}: a ParameterBinding has neither source nor values")
                continue
            out.extend(_parameter_values(inline, Path(where), prefix, component, problems,
                                         mapping))
    return out


def _read_units(root: ET.Element) -> dict[str, dict]:
    units = {}
    for u in root.iterfind("ssd:Units/ssc:Unit", NS):
        bu = u.find("ssc:BaseUnit", NS)
        units[u.get("name")] = dict(bu.attrib) if bu is not None else {}
    return units


#: (archive path, size, mtime) -> unpacked folder: a process reading one archive many
#: times (a sweep worker) unpacks it once.
_UNPACKED: dict[tuple[str, int, int], Path] = {}


def _open_ssp(path: Path, problems: list[str]) -> Path | None:
    """Unpack an .ssp archive into a temporary folder (once per process and file
    version); returns the folder."""
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    except OSError:
        key = None
    if key in _UNPACKED and _UNPACKED[key].is_dir():
        return _UNPACKED[key]
    folder = _unpack_ssp(path, problems)
    if folder is not None and key is not None:
        _UNPACKED[key] = folder
    return folder


def _unpack_ssp(path: Path, problems: list[str]) -> Path | None:
    if not zipfile.is_zipfile(path):
        problems.append(f"{path.name}: not an SSP archive (not a ZIP file)")
        return None
    tmp = Path(tempfile.mkdtemp(prefix="walkassist-ssp-"))
    # the FMUs are loaded from this copy during the run: removed when the process ends
    atexit.register(shutil.rmtree, tmp, True)
    try:
        with zipfile.ZipFile(path) as zf:
            for name in zf.namelist():
                target = (tmp / name).resolve()
                if not str(target).startswith(str(tmp.resolve())):
                    problems.append(f"{path.name}: unsafe member path {name}")
                    return None
            zf.extractall(tmp)
    except (zipfile.BadZipFile, OSError) as err:
        problems.append(f"{path.name}: unreadable SSP archive ({err})")
        return None
    return tmp


def read_system(path: str | os.PathLike, *, ssd_name: str = "SystemStructure.ssd") -> System:
    """Read an SSP 1.0 system.

    Parameters
    ----------
    path : path-like
        An ``.ssp`` archive, a folder holding ``SystemStructure.ssd``, or an ``.ssd``
        file. Relative ``source`` attributes (FMUs, ``.ssv`` files) are resolved
        against the SSD's folder (for an archive: its unpacked copy).
    ssd_name : str
        The SSD to read inside an archive or folder.

    Returns
    -------
    System

    Raises
    ------
    SystemStructureError
        Listing every problem (unknown elements in connections, duplicate names, bad
        values, ...) with the file.
    """
    path = Path(path)
    problems: list[str] = []
    if not path.exists():
        raise SystemStructureError("system not found", path=str(path))
    if path.is_dir():
        ssd = path / ssd_name
    elif path.suffix.lower() == ".ssp":
        folder = _open_ssp(path, problems)
        if folder is None:
            raise SystemStructureError("invalid SSP archive", path=str(path), problems=problems)
        ssd = folder / ssd_name
    else:
        ssd = path
    if not ssd.exists():
        raise SystemStructureError(f"no {ssd_name} in the system", path=str(path))
    root = _parse_xml(ssd, problems)
    if root is None:
        raise SystemStructureError("invalid system structure", path=str(path), problems=problems)
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SystemStructureError(
            f"root element is {root.tag}, expected ssd:SystemStructureDescription "
            f"({NS['ssd']})", path=str(path))
    base = ssd.parent
    sysel = root.find("ssd:System", NS)
    if sysel is None:
        raise SystemStructureError("no ssd:System element", path=str(path))
    if sysel.find("ssd:Elements/ssd:System", NS) is not None:
        problems.append("nested systems are not supported; flatten the system")

    components: list[Component] = []
    parameters: list[ParameterValue] = []
    names: set[str] = set()
    for c in sysel.iterfind("ssd:Elements/ssd:Component", NS):
        name = c.get("name") or ""
        where = f"component {name or '?'}"
        if not name:
            problems.append("a Component has no name")
            continue
        if name in names:
            problems.append(f"{where}: duplicate component name")
        names.add(name)
        ctype = c.get("type", "application/x-fmu-sharedlibrary")
        if ctype != "application/x-fmu-sharedlibrary":
            problems.append(f"{where}: type {ctype} is not an FMU")
        src = c.get("source")
        if not src:
            problems.append(f"{where}: no source")
            continue
        if src.startswith("file:"):
            src = src[5:]
        connectors = []
        for k in c.iterfind("ssd:Connectors/ssd:Connector", NS):
            typed = [x for x in k if x.tag.split("}")[-1] in _TYPES]
            t = typed[0].tag.split("}")[-1] if typed else None
            unit = typed[0].get("unit") if typed else None
            kind = k.get("kind", "")
            if kind not in ("input", "output", "parameter", "calculatedParameter", "inout"):
                problems.append(f"{name}.{k.get('name')}: connector kind {kind!r} is not valid")
            connectors.append(Connector(k.get("name") or "", kind, t, unit))
        multiple = 1
        step = _annotation(c, "Stepping")
        if step is not None:
            try:
                multiple = int(step.get("multiple", "1"))
                if multiple < 1:
                    raise ValueError
            except ValueError:
                problems.append(f"{where}: step multiple {step.get('multiple')!r} is not a "
                                "positive integer")
                multiple = 1
        isolated, timeout = _read_isolation(c, where, problems)
        components.append(Component(name, str((base / src).resolve()), tuple(connectors),
                                    multiple, isolated, timeout))
        parameters.extend(_bindings(c, base, name, where, problems))

    # system-level bindings come after the components' (they override them)
    parameters.extend(_bindings(sysel, base, None, f"system {sysel.get('name')}", problems))

    connections: list[Connection] = []
    for k in sysel.iterfind("ssd:Connections/ssd:Connection", NS):
        se, sc = k.get("startElement"), k.get("startConnector")
        ee, ec = k.get("endElement"), k.get("endConnector")
        if not (sc and ec):
            problems.append("a Connection lacks startConnector or endConnector")
            continue
        if not se or not ee:
            problems.append(f"connection {se}.{sc} -> {ee}.{ec}: connections to the "
                            "system's own connectors are not supported")
            continue
        for e, cn in ((se, sc), (ee, ec)):
            if e not in names:
                problems.append(f"connection {se}.{sc} -> {ee}.{ec}: no component {e}")
        connections.append(Connection(VariableId(se, sc), VariableId(ee, ec)))
    for p in parameters:
        if p.target.component not in names:
            problems.append(f"parameter {p.target} ({Path(p.source).name}): no component "
                            f"{p.target.component}")

    start, stop, step_size, algorithm, stop_signal = 0.0, None, 0.01, "gauss-seidel", None
    scenario_text = None
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        sc = _annotation(de, "Scenario")
        if sc is not None:
            scenario_text = sc.text or ""
        try:
            start = float(de.get("startTime", "0"))
            stop = float(de.get("stopTime")) if de.get("stopTime") is not None else None
        except ValueError:
            problems.append("DefaultExperiment: startTime/stopTime are not numbers")
        cs = _annotation(de, "CoSimulation")
        if cs is not None:
            try:
                step_size = float(cs.get("stepSize", step_size))
                if not step_size > 0:
                    raise ValueError
            except ValueError:
                problems.append(f"step size {cs.get('stepSize')!r} is not a positive number")
            algorithm = cs.get("algorithm", algorithm)
            if algorithm not in ("gauss-seidel", "jacobi"):
                problems.append(f"algorithm {algorithm!r} is not gauss-seidel or jacobi")
            if cs.get("stopSignal"):
                comp, _, var = cs.get("stopSignal").partition(".")
                stop_signal = VariableId(comp, var)
                if comp not in names:
                    problems.append(f"stop signal {cs.get('stopSignal')}: no component {comp}")
    if not components:
        problems.append("the system has no components")
    if problems:
        raise SystemStructureError("invalid system structure", path=str(path), problems=problems)
    return System(
        name=sysel.get("name") or root.get("name") or path.stem, path=str(path),
        components=tuple(components), connections=tuple(connections),
        parameters=tuple(parameters), start_time=start, stop_time=stop,
        step_size=step_size, algorithm=algorithm, stop_signal=stop_signal,
        units=_read_units(root), scenario_text=scenario_text,
    )


# ---------------------------------------------------------------------------------
# checking against the FMUs
# ---------------------------------------------------------------------------------

#: SI symbols in base units: name -> (factor, kg, m, s, A, K, mol, cd, rad).
_SI = {
    "1": (1, 0, 0, 0, 0, 0, 0, 0, 0), "": (1, 0, 0, 0, 0, 0, 0, 0, 0),
    "m": (1, 0, 1, 0, 0, 0, 0, 0, 0), "cm": (0.01, 0, 1, 0, 0, 0, 0, 0, 0),
    "mm": (0.001, 0, 1, 0, 0, 0, 0, 0, 0), "km": (1000, 0, 1, 0, 0, 0, 0, 0, 0),
    "kg": (1, 1, 0, 0, 0, 0, 0, 0, 0), "g": (0.001, 1, 0, 0, 0, 0, 0, 0, 0),
    "s": (1, 0, 0, 1, 0, 0, 0, 0, 0), "ms": (0.001, 0, 0, 1, 0, 0, 0, 0, 0),
    "Hz": (1, 0, 0, -1, 0, 0, 0, 0, 0), "1/s": (1, 0, 0, -1, 0, 0, 0, 0, 0),
    "rad": (1, 0, 0, 0, 0, 0, 0, 0, 1), "deg": (0.017453292519943295, 0, 0, 0, 0, 0, 0, 0, 1),
    "rad/s": (1, 0, 0, -1, 0, 0, 0, 0, 1), "deg/s": (0.017453292519943295, 0, 0, -1, 0, 0, 0, 0, 1),
    "m/s": (1, 0, 1, -1, 0, 0, 0, 0, 0), "km/h": (1 / 3.6, 0, 1, -1, 0, 0, 0, 0, 0),
    "m/s2": (1, 0, 1, -2, 0, 0, 0, 0, 0), "m/s^2": (1, 0, 1, -2, 0, 0, 0, 0, 0),
    "N": (1, 1, 1, -2, 0, 0, 0, 0, 0), "kN": (1000, 1, 1, -2, 0, 0, 0, 0, 0),
    "N.m": (1, 1, 2, -2, 0, 0, 0, 0, 0), "N m": (1, 1, 2, -2, 0, 0, 0, 0, 0),
    "Nm": (1, 1, 2, -2, 0, 0, 0, 0, 0), "J": (1, 1, 2, -2, 0, 0, 0, 0, 0),
    "W": (1, 1, 2, -3, 0, 0, 0, 0, 0), "kg.m2": (1, 1, 2, 0, 0, 0, 0, 0, 0),
    "kg m2": (1, 1, 2, 0, 0, 0, 0, 0, 0),
    "A": (1, 0, 0, 0, 1, 0, 0, 0, 0), "K": (1, 0, 0, 0, 0, 1, 0, 0, 0),
}


#: The SSP ``ssc:BaseUnit`` attributes, in the order of :data:`_SI`'s exponents.
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _unit_key(unit: str | None, units: Mapping[str, dict]):
    """``(factor, offset, kg, m, s, A, K, mol, cd, rad)`` of ``unit`` from ``units``
    (SSD or FMU unit definitions: base-unit attributes) or the SI table; the name itself
    when unknown; None without a unit."""
    if unit is None:
        return None
    if unit in units and units[unit]:
        bu = units[unit]
        return tuple([float(bu.get("factor", 1)), float(bu.get("offset", 0))] +
                     [int(bu.get(k, 0)) for k in _BASE])
    if unit in _SI:
        factor, *exponents = _SI[unit]
        return tuple([float(factor), 0.0] + [int(x) for x in exponents])
    return unit


def base_unit(unit: str, units: Mapping[str, dict] | None = None) -> dict[str, str] | None:
    """The ``ssc:BaseUnit`` attributes of ``unit`` (those that differ from their
    defaults), from ``units`` or the SI table; None when the unit is unknown."""
    key = _unit_key(unit, units or {})
    if not isinstance(key, tuple):
        return None
    factor, offset, *exponents = key
    out = {k: str(e) for k, e in zip(_BASE, exponents) if e}
    if factor != 1.0:
        out["factor"] = repr(factor)
    if offset != 0.0:
        out["offset"] = repr(offset)
    return out


def unit_conversion(a: str | None, b: str | None,
                    units: Mapping[str, dict] | None = None) -> tuple[float, float] | None:
    """How a value in unit ``a`` becomes one in unit ``b``: ``(factor, offset)`` with
    ``value_b = factor * value_a + offset``, as SSP 1.0 converts between connectors whose
    units have the same base-unit exponents (through SI: ``(x f_a + o_a - o_b) / f_b``);
    ``(1.0, 0.0)`` for equal or missing units; None when they cannot be converted
    (other exponents, or a unit that is not known)."""
    if a is None or b is None or a == b:
        return 1.0, 0.0
    ka, kb = _unit_key(a, units or {}), _unit_key(b, units or {})
    if not (isinstance(ka, tuple) and isinstance(kb, tuple)) or ka[2:] != kb[2:]:
        return None
    factor, offset = ka[0] / kb[0], (ka[1] - kb[1]) / kb[0]
    if abs(factor - 1.0) <= 1e-12 and abs(offset) <= 1e-12 * max(1.0, abs(kb[1])):
        return 1.0, 0.0
    return factor, offset


def units_compatible(a: str | None, b: str | None,
                     units: Mapping[str, dict] | None = None) -> bool:
    """Whether a value in unit ``a`` may be fed unchanged to a variable in unit ``b``:
    missing units, equal ones, or the same base-unit exponents, factor and offset
    (``"N.m"`` and ``"J"``). (:func:`unit_conversion` says how to convert the others.)"""
    return unit_conversion(a, b, units) == (1.0, 0.0)


def connection_conversions(system: System, descriptions: Mapping[str, Any]
                           ) -> dict[Connection, tuple[float, float]]:
    """The connections whose end converts the start's value (``kN`` -> ``N``), with
    ``(factor, offset)`` (see :func:`unit_conversion`); units of the SSD connectors where
    they give one, else of the FMU variables."""
    units = system_units(system, descriptions)
    out = {}
    for c in system.connections:
        ua, ub = (connector_unit(system, descriptions, vid) for vid in (c.start, c.end))
        conv = unit_conversion(ua, ub, units)
        if conv is not None and conv != (1.0, 0.0):
            out[c] = conv
    return out


def system_units(system: System, descriptions: Mapping[str, Any]) -> dict[str, dict]:
    """Unit definitions in force: the FMUs' (``UnitDefinitions``), over them the SSD's."""
    units: dict[str, dict] = {}
    for d in descriptions.values():
        units.update(getattr(d, "units", None) or {})
    units.update(system.units)
    return units


def connector_unit(system: System, descriptions: Mapping[str, Any], vid: VariableId
                   ) -> str | None:
    """The unit of ``vid``: its SSD connector's, else its FMU variable's."""
    comp = system.component(vid.component)
    for k in (comp.connectors if comp is not None else ()):
        if k.name == vid.variable and k.unit:
            return k.unit
    d = descriptions.get(vid.component)
    v = d.variable(vid.variable) if d is not None else None
    return v.unit if v is not None else None


def _bound(text: str | None, integer: bool) -> float | int | None:
    if text is None:
        return None
    try:
        return int(text) if integer else float(text)
    except ValueError:
        return float(text)


def bounds_problems(system: System, descriptions: Mapping[str, Any]
                    ) -> list[tuple[VariableId, str]]:
    """Every parameter and start value outside the ``min``/``max`` its modelDescription
    declares, or the range of its integer type (``Int8``: -128 .. 127, ...).

    The values are the system's parameters (``.ssv``, ``--param``) and, for the
    variables they do not set, the FMUs' own start values.

    Returns
    -------
    list of (VariableId, str)
        The variable and what is wrong, e.g. ``"value -25 is below the minimum 0"``.
    """
    problems: list[tuple[VariableId, str]] = []
    params = system.parameter_map()
    for comp in system.components:
        d = descriptions[comp.name]
        fmi3 = d.fmi_version.startswith("3")
        for v in d.variables:
            vid = VariableId(comp.name, v.name)
            given = params.get(vid)
            text = given.value if given is not None else v.start
            if text is None or v.type not in ("Real", "Integer", "Enumeration"):
                continue
            try:
                value = parse_value(v.fmi_type, text, shape=v.shape)
            except ConfigurationError:
                continue  # not a value of its type: check_system reports it
            integer = v.type != "Real"
            lo, hi = _bound(v.min, integer), _bound(v.max, integer)
            typed = "Int64" if v.fmi_type == "Enumeration" and fmi3 else v.fmi_type
            lo_type, hi_type = INTEGER_RANGES.get(typed, (None, None))
            shown = text.strip() if isinstance(text, str) else repr(text)
            for x in (value if v.shape else (value,)):
                if x != x:  # NaN: within no bounds
                    why = "is not a number"
                elif lo is not None and x < lo:
                    why = f"is below the minimum {v.min}"
                elif hi is not None and x > hi:
                    why = f"is above the maximum {v.max}"
                elif lo_type is not None and not lo_type <= x <= hi_type:
                    why = f"is outside the range of {typed} ({lo_type} .. {hi_type})"
                else:
                    continue
                bounds = f" (bounds {v.min if v.min is not None else '-inf'} .. " \
                         f"{v.max if v.max is not None else 'inf'})" \
                    if why == "is not a number" else ""
                problems.append((vid, f"value {shown} {why}{bounds}"))
                break
    return problems


def check_bounds(system: System, descriptions: Mapping[str, Any]) -> None:
    """Check every parameter and start value against the declared bounds
    (:func:`bounds_problems`); the execution does it before instantiating the FMUs.

    Raises
    ------
    ParameterError
        Naming every value out of bounds, its variable and the bound (exit status 2).
    """
    problems = bounds_problems(system, descriptions)
    if len(problems) == 1:
        (vid, why), = problems
        raise ParameterError(why, path=system.path, component=vid.component,
                             variable=vid.variable)
    if problems:
        raise ParameterError(f"{len(problems)} values out of their declared bounds",
                             path=system.path,
                             problems=[f"{vid}: {why}" for vid, why in problems])


def check_system(system: System, descriptions: Mapping[str, Any]) -> None:
    """Check ``system`` against its FMUs before the first step.

    Every connection must join an existing output to an existing input of the same type
    and a compatible unit; no input may be driven twice; every parameter must name an
    existing, settable variable with a value of its type; an unconnected input must
    have a start value (from the FMU or a parameter); SSD connectors must match the FMU;
    the stop signal must be a Boolean output.

    Parameters
    ----------
    system : System
    descriptions : Mapping[str, SlaveDescription]
        The FMUs' descriptions by component name.

    Raises
    ------
    SystemStructureError
        Listing every problem, each naming ``component.variable``.
    """
    problems: list[str] = []
    units = system_units(system, descriptions)

    def var(vid: VariableId):
        d = descriptions.get(vid.component)
        return None if d is None else d.variable(vid.variable)

    for comp in system.components:
        d = descriptions[comp.name]
        for k in comp.connectors:
            v = d.variable(k.name)
            if v is None:
                problems.append(f"{comp.name}.{k.name}: connector has no variable in "
                                f"{Path(d.path).name}")
                continue
            if k.type is not None and k.type != v.type:
                problems.append(f"{comp.name}.{k.name}: connector type {k.type} but the FMU "
                                f"declares {v.type}")
            if not units_compatible(k.unit, v.unit, units):
                problems.append(f"{comp.name}.{k.name}: connector unit {k.unit} but the FMU "
                                f"declares {v.unit}")
    driven: dict[VariableId, Connection] = {}
    for c in system.connections:
        s, e = var(c.start), var(c.end)
        if s is None:
            problems.append(f"{c.start}: unknown variable (connection {c})")
        elif s.causality not in ("output",):
            problems.append(f"{c.start}: is {s.causality}, not an output (connection {c})")
        if e is None:
            problems.append(f"{c.end}: unknown variable (connection {c})")
        elif e.causality != "input":
            problems.append(f"{c.end}: is {e.causality}, not an input (connection {c})")
        if s is not None and e is not None:
            why = connection_problem(s, e, labels=(str(c.start), str(c.end)))
            if why is not None:
                problems.append(f"{c.end}: {why}")
            else:
                us, ue = (connector_unit(system, descriptions, vid) for vid in (c.start, c.end))
                if unit_conversion(us, ue, units) is None:
                    problems.append(f"{c.end}: unit mismatch: {c.start} is in {us}, "
                                    f"{c.end} expects {ue} (no conversion between them)")
        if c.end in driven:
            problems.append(f"{c.end}: input driven twice (by {driven[c.end].start} and "
                            f"{c.start})")
        else:
            driven[c.end] = c
    params = system.parameter_map()
    for p in params.values():
        v = var(p.target)
        if v is None:
            problems.append(f"{p.target}: unknown variable (parameter from "
                            f"{Path(p.source).name or 'the command line'})")
            continue
        if v.causality not in ("parameter", "input") or v.variability == "constant":
            problems.append(f"{p.target}: is {v.variability} {v.causality}, it cannot be set")
            continue
        try:
            parse_value(v.fmi_type, p.value, shape=v.shape)
        except ConfigurationError as err:
            problems.append(f"{p.target}: {err.message}" if v.shape else
                            f"{p.target}: {p.value!r} is not a {v.fmi_type} value")
        if v.type == "Real" and p.unit and not units_compatible(p.unit, v.unit, units):
            problems.append(f"{p.target}: parameter in {p.unit}, the FMU expects {v.unit}")
    for comp in system.components:
        d = descriptions[comp.name]
        for v in d.by_causality("input"):
            vid = VariableId(comp.name, v.name)
            if vid not in driven and vid not in params and v.start is None:
                problems.append(f"{vid}: unconnected input without a start value")
    if system.stop_signal is not None:
        v = var(system.stop_signal)
        if v is None:
            problems.append(f"{system.stop_signal}: unknown variable (stop signal)")
        elif v.type != "Boolean" or v.causality != "output":
            problems.append(f"{system.stop_signal}: the stop signal must be a Boolean output, "
                            f"it is a {v.type} {v.causality}")
    if problems:
        raise SystemStructureError(f"{len(problems)} problem(s) in the system",
                                   path=system.path, problems=problems)


# ---------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------

def _value_text(p: ParameterValue) -> str:
    if isinstance(p.value, bool):
        return "true" if p.value else "false"
    if isinstance(p.value, float):
        return repr(p.value)
    return str(p.value)


def write_parameter_set(values: Iterable[ParameterValue], path: str | os.PathLike, *,
                        name: str, component: str | None = None,
                        units: Mapping[str, Mapping] | None = None) -> None:
    """Write ``values`` as an SSP 1.0 ``.ssv`` (names ``component.variable`` unless
    ``component`` is given), declaring every unit it uses in ``ssv:Units`` (their base
    units from ``units``, unit name -> ``ssc:BaseUnit`` attributes, or the SI table).

    Raises
    ------
    SystemStructureError
        When a unit used has no definition.
    """
    root = ET.Element(_q("ssv", "ParameterSet"), {"version": "1.0", "name": name})
    ps = ET.SubElement(root, _q("ssv", "Parameters"))
    used = []
    for p in values:
        nm = p.target.variable if component else str(p.target)
        e = ET.SubElement(ps, _q("ssv", "Parameter"), {"name": nm})
        attrs = {"value": _value_text(p)}
        if p.unit and p.type == "Real":
            attrs["unit"] = p.unit
            used.append(p.unit)
        ET.SubElement(e, _q("ssv", p.type), attrs)
    _write_units(root, _q("ssv", "Units"), used, units or {}, path)
    ET.indent(root)
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="UTF-8")


def _write_units(root: ET.Element, tag: str, used: Iterable[str],
                 units: Mapping[str, Mapping], path: Any) -> None:
    """Append the ``Units`` element ``tag`` declaring each unit of ``used`` (once, in
    order) with its ``ssc:BaseUnit``; nothing when none is used."""
    names = list(dict.fromkeys(used))
    if not names:
        return
    unknown = [u for u in names if base_unit(u, units) is None]
    if unknown:
        raise SystemStructureError("units without a definition (declare them in the FMU's "
                                   "UnitDefinitions or the SSD's Units): "
                                   + ", ".join(unknown), path=str(path))
    us = ET.SubElement(root, tag)
    for name in names:
        ET.SubElement(ET.SubElement(us, _q("ssc", "Unit"), {"name": name}),
                      _q("ssc", "BaseUnit"), base_unit(name, units))


def write_ssd(system: System, path: str | os.PathLike, *,
              sources: Mapping[str, str] | None = None,
              parameter_sets: Iterable[str] = (),
              inline_parameters: bool = False,
              units: Mapping[str, Mapping] | None = None) -> None:
    """Write ``system`` as SystemStructure.ssd (SSP 1.0), declaring every unit it uses
    (connectors, inline parameters; and those of ``system.units``) in ``ssd:Units``.

    Parameters
    ----------
    system : System
    path : path-like
    sources : Mapping[str, str], optional
        Component name -> ``source`` attribute to write (default: the component's path).
    parameter_sets : iterable of str
        ``source`` URIs of ``.ssv`` files to bind at system level.
    inline_parameters : bool
        Write the system's parameter values inline in the SSD (one ParameterBinding).
    units : Mapping[str, Mapping], optional
        Unit definitions (name -> ``ssc:BaseUnit`` attributes, e.g. the FMUs',
        :func:`system_units`) for the units the SI table lacks; ``system.units`` over them.

    Raises
    ------
    SystemStructureError
        When a unit used has no definition.
    """
    sources = dict(sources or {})
    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": system.name,
                       "generationTool": "walkassist"})
    sysel = ET.SubElement(root, _q("ssd", "System"), {"name": system.name})
    pbs = None
    if parameter_sets or (inline_parameters and system.parameters):
        pbs = ET.SubElement(sysel, _q("ssd", "ParameterBindings"))
        for src in parameter_sets:
            ET.SubElement(pbs, _q("ssd", "ParameterBinding"), {"source": src})
        if inline_parameters and system.parameters:
            pb = ET.SubElement(pbs, _q("ssd", "ParameterBinding"))
            pv = ET.SubElement(pb, _q("ssd", "ParameterValues"))
            ps = ET.SubElement(pv, _q("ssv", "ParameterSet"), {"version": "1.0",
                                                                 "name": system.name})
            plist = ET.SubElement(ps, _q("ssv", "Parameters"))
            for p in system.parameter_map().values():
                e = ET.SubElement(plist, _q("ssv", "Parameter"), {"name": str(p.target)})
                attrs = {"value": _value_text(p)}
                if p.unit and p.type == "Real":
                    attrs["unit"] = p.unit
                ET.SubElement(e, _q("ssv", p.type), attrs)
    # ssd:System sequence: Connectors?, ElementGeometry?, ParameterBindings?, Elements?, ...
    elements = ET.SubElement(sysel, _q("ssd", "Elements"))
    for c in system.components:
        ce = ET.SubElement(elements, _q("ssd", "Component"), {
            "name": c.name, "type": "application/x-fmu-sharedlibrary",
            "source": sources.get(c.name, c.source)})
        if c.connectors:
            ks = ET.SubElement(ce, _q("ssd", "Connectors"))
            for k in c.connectors:
                ke = ET.SubElement(ks, _q("ssd", "Connector"), {"name": k.name, "kind": k.kind})
                if k.type:
                    ET.SubElement(ke, _q("ssc", k.type), {"unit": k.unit} if k.unit else {})
        if c.step_multiple != 1 or c.isolated or c.step_timeout is not None:
            an = ET.SubElement(ET.SubElement(ce, _q("ssd", "Annotations")),
                               _q("ssc", "Annotation"), {"type": ANNOTATION_TYPE})
            if c.step_multiple != 1:
                ET.SubElement(an, _q("wa", "Stepping"), {"multiple": str(c.step_multiple)})
            if c.isolated or c.step_timeout is not None:
                ET.SubElement(an, _q("wa", "Isolation"), {} if c.step_timeout is None
                              else {"stepTimeout": repr(float(c.step_timeout))})
    if system.connections:
        cs = ET.SubElement(sysel, _q("ssd", "Connections"))
        for k in system.connections:
            ET.SubElement(cs, _q("ssd", "Connection"), {
                "startElement": k.start.component, "startConnector": k.start.variable,
                "endElement": k.end.component, "endConnector": k.end.variable})
    used = [k.unit for c in system.components for k in c.connectors if k.unit]
    if inline_parameters:
        used += [p.unit for p in system.parameters if p.unit and p.type == "Real"]
    _write_units(root, _q("ssd", "Units"), list(system.units) + used,
                 {**(units or {}), **system.units}, path)
    de_attrs = {"startTime": repr(float(system.start_time))}
    if system.stop_time is not None:
        de_attrs["stopTime"] = repr(float(system.stop_time))
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), de_attrs)
    an = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                       {"type": ANNOTATION_TYPE})
    cs_attrs = {"stepSize": repr(float(system.step_size)), "algorithm": system.algorithm}
    if system.stop_signal is not None:
        cs_attrs["stopSignal"] = str(system.stop_signal)
    ET.SubElement(an, _q("wa", "CoSimulation"), cs_attrs)
    if system.scenario_text:
        ET.SubElement(an, _q("wa", "Scenario"), {"format": "toml"}).text = system.scenario_text
    ET.indent(root)
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="UTF-8")


def write_ssp(system: System, out: str | os.PathLike, *, name: str | None = None,
              units: Mapping[str, Mapping] | None = None) -> Path:
    """Write ``system`` as a self-contained ``.ssp`` archive: the FMUs under
    ``resources/``, the effective parameter values as ``resources/<name>.ssv`` bound at
    system level, and ``SystemStructure.ssd``; both declare every unit they use (from
    ``units``, e.g. :func:`system_units`, or the SI table).

    Raises
    ------
    FMUError
        When a component's FMU file does not exist.
    """
    out = Path(out)
    name = name or system.name
    missing = [c for c in system.components if not Path(c.source).is_file()]
    if missing:
        raise FMUError("FMU not found", path=missing[0].source, component=missing[0].name)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="walkassist-export-") as tmp:
        tmp = Path(tmp)
        (tmp / "resources").mkdir()
        sources = {}
        for c in system.components:
            rel = f"resources/{Path(c.source).name}"
            if not (tmp / rel).exists():
                shutil.copyfile(c.source, tmp / rel)
            sources[c.name] = rel
        ssv = f"resources/{name}.ssv"
        units = {**(units or {}), **system.units}
        write_parameter_set(system.parameter_map().values(), tmp / ssv, name=name,
                            units=units)
        write_ssd(system, tmp / "SystemStructure.ssd", sources=sources, parameter_sets=[ssv],
                  units=units)
        partial = out.with_suffix(out.suffix + ".part")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.write(tmp / "SystemStructure.ssd", "SystemStructure.ssd")
            for f in sorted((tmp / "resources").iterdir()):
                zf.write(f, f"resources/{f.name}")
        os.replace(partial, out)
    return out
