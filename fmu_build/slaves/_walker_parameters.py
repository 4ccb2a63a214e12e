"""The walker's physical parameters as FMU variables, declared once.

The walker FMU declares them for its plant; the controller FMU declares the same names
for its own copy of the model (which a study may set differently on purpose).
"""

from __future__ import annotations

from ...models.walker.dynamics import WalkerModel, WalkerParameters
from .base import Check, VarType, parameter

__all__ = ["walker_parameter_variables", "walker_model"]

_P = WalkerParameters()


def walker_parameter_variables(whose: str = "") -> tuple:
    """Declarations of ``m``, ``I11``, ``I22``, ``I33``, ``I13``, ``r``, ``b``, ``g`` and
    ``model`` (String: ``"corrected"``, the default, or ``"paper"``).

    Parameters
    ----------
    whose : str, optional
        Qualifier added to each description, e.g. ``"controller's copy"``.
    """
    q = f", {whose}" if whose else ""
    return (
        parameter("m", _P.m, "kg", f"Mass{q} [kg]", check=Check.POSITIVE),
        parameter("I11", _P.I11, "kg.m2", f"Body inertia I11{q} [kg m2]"),
        parameter("I22", _P.I22, "kg.m2", f"Body inertia I22{q} [kg m2]"),
        parameter("I33", _P.I33, "kg.m2", f"Body inertia I33 about the vertical{q} [kg m2]",
                  check=Check.POSITIVE),
        parameter("I13", _P.I13, "kg.m2", f"Body inertia I13{q} [kg m2]"),
        parameter("r", _P.r, "m", f"Wheel radius{q} [m]", check=Check.POSITIVE),
        parameter("b", _P.b, "m", f"Half the distance between the wheels{q} [m]",
                  check=Check.POSITIVE),
        parameter("g", _P.g, "m/s2", f"Gravity{q} [m/s2]"),
        parameter("model", _P.model.value, None,
                  f"Equations of motion{q}: 'corrected' (Lagrange, energy-conserving) or "
                  "'paper' (eq. 11-12 as printed)", type=VarType.STRING),
    )


def walker_model(value: str):
    """The :class:`WalkerModel` named ``value``; an unknown name is returned as it is,
    for :meth:`WalkerParameters.validate` to report with the other problems."""
    try:
        return WalkerModel(str(value).strip().lower())
    except ValueError:
        return value
