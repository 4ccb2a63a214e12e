"""Real-time pacing: master time held to the wall clock.

A person or a piece of hardware in the loop needs the simulation to run no faster than
the clock on the wall. :class:`RealTimePacer` is an observer that, after every
communication step, waits until the wall clock has caught up with the master's time
divided by the factor (1.0: real time, 0.5: half speed, 2.0: twice as fast), as
libcosim's real-time execution does. It never waits to make up for lost time: a step
that ends late is reported as lag, and the next one is due at its own absolute time,
so the lag does not add up. Without a pacer the master runs as fast as it can.

:class:`WallClockPacer` is the clock alone (for anything that replays times, such as
``walkassist serve``); :class:`RealTimePacer` puts it behind the observer interface.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

from ...errors import ConfigurationError
from ..observer import ExecutionView, Observer

__all__ = ["RealTimePacer", "WallClockPacer", "PacingReport", "check_factor"]


def check_factor(factor: float) -> float:
    """``factor`` as a float when it is finite and > 0, else a :class:`ConfigurationError`."""
    try:
        value = float(factor)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ConfigurationError(f"real-time factor {factor!r}: give a number > 0 "
                                 "(1.0 = real time, 0.5 = half speed)")
    return value


@dataclass(frozen=True)
class PacingReport:
    """What pacing achieved.

    Attributes
    ----------
    factor : float
        Simulated seconds per wall-clock second that was asked for.
    simulated_time : float
        Simulated time paced [s].
    wall_time : float
        Wall-clock time from the first paced instant to the last [s].
    worst_lag : float
        Largest delay of a step behind its wall-clock due time [s] (0 when every step
        was on time).
    late_steps : int
        Steps that ended after their due time (by more than 1 ms).
    steps : int
    """

    factor: float
    simulated_time: float
    wall_time: float
    worst_lag: float
    late_steps: int
    steps: int

    def summary(self) -> dict:
        """JSON-ready dict."""
        return {"factor": self.factor, "simulated_time": self.simulated_time,
                "wall_time": self.wall_time, "worst_lag": self.worst_lag,
                "late_steps": self.late_steps, "steps": self.steps}


#: A step later than this behind its due time counts as late [s].
_LATE_S = 1e-3


class WallClockPacer:
    """Holds a clock of simulated nanoseconds to the wall clock.

    Parameters
    ----------
    factor : float
        Simulated seconds per wall-clock second (> 0).
    clock, sleep : callable, optional
        The wall clock [s] and a sleep [s]; default ``time.perf_counter`` and
        ``time.sleep`` (tests may pass others).

    Raises
    ------
    ConfigurationError
        ``factor`` not finite and > 0.
    """

    def __init__(self, factor: float, *, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.factor = check_factor(factor)
        self._clock = clock
        self._sleep = sleep
        self._t0_ns: int | None = None
        self._wall0 = 0.0
        self._last_ns = 0
        self._last_wall = 0.0
        self.worst_lag = 0.0
        self.late_steps = 0
        self.steps = 0

    def start(self, time_ns: int) -> None:
        """Simulated ``time_ns`` is now."""
        self._t0_ns = self._last_ns = int(time_ns)
        self._wall0 = self._last_wall = self._clock()

    def wait_until(self, time_ns: int) -> float:
        """Sleep until simulated ``time_ns`` is due; return the lag [s] (0 when on time).

        The first call starts the clock when :meth:`start` was not called.
        """
        if self._t0_ns is None:
            self.start(time_ns)
            return 0.0
        due = self._wall0 + (int(time_ns) - self._t0_ns) * 1e-9 / self.factor
        now = self._clock()
        lag = now - due
        if lag < 0:
            self._sleep(-lag)
            lag = 0.0
        elif lag > _LATE_S:
            self.late_steps += 1
        if lag > self.worst_lag:
            self.worst_lag = lag
        self.steps += 1
        self._last_ns = int(time_ns)
        self._last_wall = max(self._clock(), due)
        return lag

    def report(self) -> PacingReport:
        """The pacing so far."""
        t0 = self._last_ns if self._t0_ns is None else self._t0_ns
        return PacingReport(factor=self.factor, simulated_time=(self._last_ns - t0) * 1e-9,
                            wall_time=self._last_wall - self._wall0,
                            worst_lag=self.worst_lag, late_steps=self.late_steps,
                            steps=self.steps)


class RealTimePacer(Observer):
    """An observer that paces the execution to the wall clock (see the module docstring).

    Put it before the observers that publish live data, so that a step's messages go
    out when the step is due. :attr:`report` holds the outcome after the run.

    Parameters
    ----------
    factor : float, default 1.0
        Simulated seconds per wall-clock second (> 0): 1.0 real time, 0.5 half speed.

    Raises
    ------
    ConfigurationError
        ``factor`` not finite and > 0.
    """

    def __init__(self, factor: float = 1.0, *,
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self._pacer = WallClockPacer(factor, clock=clock, sleep=sleep)
        self.factor = self._pacer.factor

    def simulation_initialized(self, view: ExecutionView, time_ns: int) -> None:
        """Start the clock: the initial state is due now."""
        self._pacer.start(time_ns)

    def step_complete(self, view: ExecutionView, step_size_ns: int, time_ns: int) -> None:
        """Wait until ``time_ns`` is due."""
        self._pacer.wait_until(time_ns)

    @property
    def report(self) -> PacingReport:
        """The pacing so far (:class:`PacingReport`)."""
        return self._pacer.report()
