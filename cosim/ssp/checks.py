"""Checking a system against its FMUs' modelDescriptions before the first step.

:func:`check_system`: connections (output to input, type, shape, unit), parameters
(settable, a value of their type), unconnected inputs, SSD connectors, the stop signal;
:func:`check_bounds`: every parameter and start value within its declared ``min``/``max``
and the range of its type. Both gather every problem into one error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from ...errors import ConfigurationError, ParameterError, SystemStructureError
from ..fmi.description import INTEGER_RANGES
from .reader import parse_value
from .system import Connection, System, VariableId
from .units import connector_unit, system_units, unit_conversion, units_compatible

__all__ = ["check_system", "check_bounds", "bounds_problems", "connection_problem"]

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
        raise SystemStructureError(f"{len(problems)} problem{'' if len(problems) == 1 else 's'} "
                                   "in the system",
                                   path=system.path, problems=problems)
