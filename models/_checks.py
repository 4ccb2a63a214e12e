"""Range checks of model parameters, shared by the plain models' ``validate`` methods.

Each check yields one line per bad value, in the form the error family prints
(``"name = value must be ..."``), so a validation can gather every problem at once.
"""

from __future__ import annotations

import math
from typing import Iterable

__all__ = ["value_problems"]

_RULES = {
    "finite": (math.isfinite, "must be finite"),
    "positive": (lambda v: math.isfinite(v) and v > 0.0, "must be finite and > 0"),
    "nonnegative": (lambda v: math.isfinite(v) and v >= 0.0, "must be finite and >= 0"),
}


def value_problems(checks: Iterable[tuple[str, float, str]]) -> list[str]:
    """The problems among ``(name, value, rule)`` triples, in their order.

    Parameters
    ----------
    checks : iterable of (str, float, str)
        Variable name, its value, and the rule: ``"finite"``, ``"positive"`` (finite and
        > 0) or ``"nonnegative"`` (finite and >= 0).

    Returns
    -------
    list of str
        One ``"name = value must be ..."`` line per value that breaks its rule.
    """
    problems = []
    for name, value, rule in checks:
        ok, text = _RULES[rule]
        if not ok(value):
            problems.append(f"{name} = {value!r} {text}")
    return problems
