"""Manipulators: may change variable values before a communication step.

A manipulator is told :meth:`Manipulator.step_commencing` before every step and may
write through the :class:`ValueWriter` it receives. :class:`ScheduledValues` applies a
scenario's timed events (:class:`~walkassist.cosim.scenario.ValueEvent`).
"""

from __future__ import annotations

from typing import Any, Protocol, Sequence

from .system import VariableId

__all__ = ["ValueWriter", "Manipulator", "ScheduledValues"]


class ValueWriter(Protocol):
    """What a manipulator may do to an execution."""

    def set_value(self, variable: VariableId, value: Any) -> None:
        """Set ``variable`` (a parameter or an unconnected input) to ``value``."""
        ...


class Manipulator:
    """Base class of manipulators; a no-op."""

    def step_commencing(self, writer: ValueWriter, time_ns: int) -> None:
        """A step is about to start at ``time_ns``."""


class ScheduledValues(Manipulator):
    """Apply value events at their times.

    Parameters
    ----------
    events : sequence of (time_ns, VariableId, value)
        Applied at the first step starting at or after ``time_ns``.
    """

    def __init__(self, events: Sequence[tuple[int, VariableId, Any]]) -> None:
        self._events = sorted(events, key=lambda e: e[0])
        self._next = 0

    def step_commencing(self, writer: ValueWriter, time_ns: int) -> None:
        while self._next < len(self._events) and self._events[self._next][0] <= time_ns:
            _, var, value = self._events[self._next]
            writer.set_value(var, value)
            self._next += 1
