"""Scenarios in libcosim's sense: plain data, events at times, applied to an execution.

A :class:`ValueEvent` sets a parameter or an unconnected input at a master time; the
execution applies a scenario's events through
:class:`~walkassist.cosim.manipulator.ScheduledValues`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .system import VariableId

__all__ = ["ValueEvent"]


@dataclass(frozen=True)
class ValueEvent:
    """Set ``variable`` to ``value`` at ``time_ns`` [ns] of master time."""

    time_ns: int
    variable: VariableId
    value: Any
