"""Writing SSP 1.0: a system as SystemStructure.ssd (:func:`write_ssd`), its parameter
values as an ``.ssv`` (:func:`write_parameter_set`), or both with the FMUs as one
self-contained ``.ssp`` archive (:func:`write_ssp`); each declares the units it uses.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Iterable, Mapping
from xml.etree import ElementTree as ET

from ...errors import ConfigurationError, FMUError, SystemStructureError
from ..fmi.description import Implementation
from .system import ANNOTATION_TYPE, SOLVER_ATTRIBUTES, ParameterValue, System, _q
from .units import base_unit

__all__ = ["write_ssd", "write_parameter_set", "write_ssp"]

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
        attrs = {"name": c.name, "type": "application/x-fmu-sharedlibrary",
                 "source": sources.get(c.name, c.source)}
        if c.implementation is not Implementation.ANY:
            attrs["implementation"] = c.implementation.value
        ce = ET.SubElement(elements, _q("ssd", "Component"), attrs)
        if c.connectors:
            ks = ET.SubElement(ce, _q("ssd", "Connectors"))
            for k in c.connectors:
                ke = ET.SubElement(ks, _q("ssd", "Connector"), {"name": k.name, "kind": k.kind})
                if k.type:
                    ET.SubElement(ke, _q("ssc", k.type), {"unit": k.unit} if k.unit else {})
        if c.step_multiple != 1 or c.isolated or c.step_timeout is not None or c.solver:
            an = ET.SubElement(ET.SubElement(ce, _q("ssd", "Annotations")),
                               _q("ssc", "Annotation"), {"type": ANNOTATION_TYPE})
            if c.step_multiple != 1:
                ET.SubElement(an, _q("wa", "Stepping"), {"multiple": str(c.step_multiple)})
            if c.isolated or c.step_timeout is not None:
                ET.SubElement(an, _q("wa", "Isolation"), {} if c.step_timeout is None
                              else {"stepTimeout": repr(float(c.step_timeout))})
            if c.solver is not None:
                ET.SubElement(an, _q("wa", "Solver"), {
                    "method": c.solver.method.value,
                    **{SOLVER_ATTRIBUTES[k]: repr(float(v))
                       for k, v in c.solver.settings().items()}})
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
    ConfigurationError
        When ``out`` is a folder. A failed write leaves no file behind.
    """
    out = Path(out)
    name = name or system.name
    missing = [c for c in system.components if not Path(c.source).is_file()]
    if missing:
        raise FMUError("FMU not found", path=missing[0].source, component=missing[0].name)
    if out.is_dir():
        raise ConfigurationError("is a folder: give the archive's file name, e.g. "
                                 f"{out / (name + '.ssp')}", path=out)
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
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.write(tmp / "SystemStructure.ssd", "SystemStructure.ssd")
                for f in sorted((tmp / "resources").iterdir()):
                    zf.write(f, f"resources/{f.name}")
            os.replace(partial, out)
        finally:  # nothing left behind when it fails
            partial.unlink(missing_ok=True)
    return out
