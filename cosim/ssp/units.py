"""The unit algebra of SSP 1.0 connections: units as SI base-unit exponents with a factor
and an offset (``ssc:BaseUnit``), from the SSD's or the FMUs' unit definitions or an SI
table; which units convert into which (``kN`` -> ``N``: :func:`unit_conversion`), and the
conversions a system's connections need (:func:`connection_conversions`).
"""

from __future__ import annotations

from typing import Any, Mapping

from .system import Connection, System, VariableId

__all__ = ["units_compatible", "unit_conversion", "base_unit", "connection_conversions",
           "system_units", "connector_unit"]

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
