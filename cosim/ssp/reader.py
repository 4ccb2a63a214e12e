"""Reading SSP 1.0: an ``.ssp`` archive, an unpacked SSP folder or a bare ``.ssd`` file.

:func:`read_system` reads SystemStructure.ssd (components, connectors, connections and
parameter bindings, inline or to ``.ssv`` parameter sets, with their ``.ssm`` parameter
mappings) into a :class:`~.system.System`, gathering every problem into one
:class:`~walkassist.errors.SystemStructureError` naming ``component.variable`` and the
file; :func:`read_parameter_set` reads an ``.ssv``; :func:`parse_value` turns an SSP/FMI
value's text into its Python value.
"""

from __future__ import annotations

import atexit
import math
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping
from xml.etree import ElementTree as ET

from ...errors import ConfigurationError, SystemStructureError
from ..fmi.description import Implementation
from ..fmi.solvers import Method, SolverSpec
from .system import (_TYPES, ANNOTATION_TYPE, NS, SOLVER_ATTRIBUTES, Component, Connection,
                     Connector, ParameterValue, System, VariableId, _q)

__all__ = ["read_system", "read_parameter_set", "parse_value"]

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


def _read_implementation(component: ET.Element, where: str,
                         problems: list[str]) -> Implementation:
    """SSP's ``implementation`` attribute of an ``ssd:Component`` (default ``any``)."""
    text = component.get("implementation", "any")
    try:
        return Implementation(text)
    except ValueError:
        problems.append(f"{where}: implementation {text!r} is not one of "
                        + ", ".join(i.value for i in Implementation))
        return Implementation.ANY


#: ``<wa:Solver>`` attributes -> SolverSpec fields
_SOLVER_FIELDS = {attribute: name for name, attribute in SOLVER_ATTRIBUTES.items()}


def _read_solver(component: ET.Element, where: str, problems: list[str]) -> SolverSpec | None:
    """``<wa:Solver method="cvode" rtol="1e-6" atol=".." maxStep=".." step=".."/>`` of an
    ``ssd:Component`` (how the master integrates a Model Exchange FMU), or None."""
    el = _annotation(component, "Solver")
    if el is None:
        return None
    unknown = sorted(set(el.attrib) - set(_SOLVER_FIELDS) - {"method"})
    if unknown:
        problems.append(f"{where}: Solver attribute {unknown[0]!r} is not one of method, "
                        + ", ".join(_SOLVER_FIELDS))
        return None
    try:
        method = Method(el.get("method", Method.CVODE.value))
        return SolverSpec.from_settings(method, {_SOLVER_FIELDS[k]: v for k, v in
                                                 el.attrib.items() if k != "method"},
                                        where=f"{where}: ")
    except ValueError:
        problems.append(f"{where}: solver {el.get('method')!r} is not one of "
                        + ", ".join(m.value for m in Method))
    except ConfigurationError as err:
        problems.append(err.message)
    return None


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
                                    multiple, isolated, timeout,
                                    _read_implementation(c, where, problems),
                                    _read_solver(c, where, problems)))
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
