"""Manipulators: may change variable values before a communication step.

Called in this order: :meth:`Manipulator.simulation_initializing` once before the slaves
are initialised, then :meth:`Manipulator.step_commencing` before every step; both
receive a :class:`ValueWriter` (the execution).

- :class:`SignalChain` manipulates the value one input receives (from its connection,
  or the value set on an unconnected input): it installs a modifier through
  :meth:`ValueWriter.modify_input`, which the algorithm applies each time it hands the
  input a value. Its stages (delay, noise, quantisation, saturation, bias, gain, rate
  limit, dropout, stuck-at, override; :class:`~walkassist.cosim.scenario.StageKind`)
  compose in order. The source output keeps its own value: the recording shows the
  manipulated value at the input and the unmanipulated one at the output.
- :class:`ScenarioEvents` applies a scenario's timed events (set, ramp, start, stop,
  retune).
- :class:`ScheduledValues` applies plain value events.

:func:`scenario_manipulators` builds them from a checked scenario. A system without
manipulators runs exactly as before: the algorithm has no modifier to call.

Each stage sees every value its input receives (one *sample* per step of the receiving
component, and one for the initialisation), also while it is not active, so that a delay switched on has its history
and a rate limit starts from the current value. The algorithm may hand an input its
value several times at one time (initialisation, iterated algebraic loops): a stage
advances its state once per sample time and gives the same output for the same input.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from .observer import EventLevel
from .scenario import (SETTINGS, Distribution, Event, EventAction, ManipulatorSpec, Scenario,
                       SignalTarget, StageKind)
from .ssp.system import VariableId

__all__ = ["ValueWriter", "Manipulator", "ScheduledValues", "SignalChain", "ScenarioEvents",
           "Stage", "make_stage", "scenario_manipulators"]

#: Random numbers drawn at once per stage (noise, dropout).
_BLOCK = 4096


class ValueWriter(Protocol):
    """What a manipulator may do to an execution."""

    def set_value(self, variable: VariableId, value: Any) -> None:
        """Set ``variable`` (a parameter or an unconnected input) to ``value``."""
        ...

    def get_value(self, variable: VariableId) -> Any:
        """The current value of ``variable``."""
        ...

    def modify_input(self, variable: VariableId, modify: Callable[[float], float]) -> None:
        """From now on, the Real input ``variable`` receives ``modify(value)`` instead of
        the value of its connection (or the value set on it)."""
        ...

    def log(self, level: int, source: str, message: str) -> None:
        """Report an event to the observers (``/log`` of the recording)."""
        ...


class Manipulator:
    """Base class of manipulators; a no-op."""

    def simulation_initializing(self, writer: ValueWriter, time_ns: int) -> None:
        """The slaves are about to be initialised at ``time_ns`` [ns]."""

    def step_commencing(self, writer: ValueWriter, time_ns: int) -> None:
        """A step is about to start at ``time_ns`` [ns]."""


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


# --------------------------------------------------------------------------------------
# stages
# --------------------------------------------------------------------------------------


class Stage:
    """One stage of a :class:`SignalChain`.

    A stage is called with each value its input receives and returns the value passed
    on; :meth:`advance` is called once per sample before the first call at that time.

    Attributes
    ----------
    spec : ManipulatorSpec
    sample_ns : int
        The receiver's step [ns].
    active : bool
        Whether it acts now (else it passes values through, keeping its history).
    enabled : bool
        Started (events may stop and start it).
    """

    stateful = False

    def __init__(self, spec: ManipulatorSpec, sample_ns: int) -> None:
        self.spec: ManipulatorSpec | None = None
        self.sample_ns = sample_ns
        self.active = False
        self.enabled = spec.enabled
        self.now_ns = 0
        self.configure(spec)

    def configure(self, spec: ManipulatorSpec) -> None:
        """Take the settings of ``spec`` (also to retune it while running)."""
        self.spec = spec

    def retune(self, settings: dict[str, Any]) -> None:
        """Change some settings."""
        self.configure(self.spec.with_settings(settings))

    def set_active(self, active: bool) -> None:
        """Start or stop acting."""
        self.active = active

    def advance(self, now_ns: int) -> None:
        """A new sample at ``now_ns`` [ns]."""
        self.now_ns = now_ns

    def __call__(self, x: float) -> float:  # pragma: no cover - every kind overrides it
        return x


class _Delay(Stage):
    stateful = True

    def configure(self, spec: ManipulatorSpec) -> None:
        super().configure(spec)
        n = int(round(spec.setting("delay") * 1e9)) // self.sample_ns
        initial = spec.setting("initial")
        self.initial = None if initial is None else float(initial)
        old = getattr(self, "buf", None)
        self.n = n
        if old is None:
            self.buf, self.idx = None, -1
            return
        history = [old[(self.idx - k) % len(old)] for k in range(len(old))]  # newest first
        history += [history[-1]] * (n + 1 - len(history))
        self.buf = list(reversed(history[:n + 1]))
        self.idx = n

    def advance(self, now_ns: int) -> None:
        self.now_ns = now_ns
        if self.buf is not None:
            self.idx = (self.idx + 1) % len(self.buf)
            self.filling = False

    def __call__(self, x: float) -> float:
        buf = self.buf
        if buf is None or (self.filling and self.initial is None):
            # the initialisation's sample: the history is the initial value, by default
            # the value the input has when the initialisation ends
            fill = x if self.initial is None else self.initial
            buf = self.buf = [fill] * (self.n + 1)
            self.idx = 0
            self.filling = True
        buf[self.idx] = x
        if not self.active:
            return x
        return buf[self.idx - self.n]  # a negative index wraps around the ring


class _Noise(Stage):
    stateful = True

    def configure(self, spec: ManipulatorSpec) -> None:
        old = self.spec
        super().configure(spec)
        self.gaussian = spec.setting("distribution") == Distribution.GAUSSIAN.value
        self.scale = float(spec.setting("std") if self.gaussian else spec.setting("half_width"))
        self.mean = float(spec.setting("mean"))
        if old is None or old.setting("seed") != spec.setting("seed") or \
                old.setting("distribution") != spec.setting("distribution"):
            self.rng = np.random.default_rng(spec.setting("seed"))
            self.draws, self.k, self.z = [], 0, 0.0

    def advance(self, now_ns: int) -> None:
        self.now_ns = now_ns
        if self.k >= len(self.draws):
            self.draws = (self.rng.standard_normal(_BLOCK) if self.gaussian
                          else self.rng.uniform(-1.0, 1.0, _BLOCK)).tolist()
            self.k = 0
        self.z = self.draws[self.k]
        self.k += 1

    def __call__(self, x: float) -> float:
        if not self.active:
            return x
        return x + self.mean + self.scale * self.z


class _Quantize(Stage):
    def configure(self, spec: ManipulatorSpec) -> None:
        super().configure(spec)
        self.step = float(spec.setting("step"))

    def __call__(self, x: float) -> float:
        if not self.active:
            return x
        return self.step * math.floor(x / self.step + 0.5)


class _Saturate(Stage):
    def configure(self, spec: ManipulatorSpec) -> None:
        super().configure(spec)
        lo, hi = spec.setting("min"), spec.setting("max")
        self.lo = -math.inf if lo is None else float(lo)
        self.hi = math.inf if hi is None else float(hi)

    def __call__(self, x: float) -> float:
        if not self.active:
            return x
        return self.lo if x < self.lo else self.hi if x > self.hi else x


class _Bias(Stage):
    def configure(self, spec: ManipulatorSpec) -> None:
        super().configure(spec)
        self.offset = float(spec.setting("offset"))

    def __call__(self, x: float) -> float:
        return x + self.offset if self.active else x


class _Gain(Stage):
    def configure(self, spec: ManipulatorSpec) -> None:
        super().configure(spec)
        self.factor = float(spec.setting("factor"))

    def __call__(self, x: float) -> float:
        return x * self.factor if self.active else x


class _Override(Stage):
    def configure(self, spec: ManipulatorSpec) -> None:
        super().configure(spec)
        self.value = float(spec.setting("value"))

    def __call__(self, x: float) -> float:
        return self.value if self.active else x


class _RateLimit(Stage):
    stateful = True

    def configure(self, spec: ManipulatorSpec) -> None:
        super().configure(spec)
        self.max_change = float(spec.setting("rate")) * self.sample_ns * 1e-9
        if not hasattr(self, "last"):
            self.last = self.previous = None

    def advance(self, now_ns: int) -> None:
        self.now_ns = now_ns
        self.previous = self.last

    def __call__(self, x: float) -> float:
        prev = self.previous
        y = x
        if self.active and prev is not None:
            d = self.max_change
            y = prev + d if x > prev + d else prev - d if x < prev - d else x
        self.last = y
        return y


class _Dropout(Stage):
    stateful = True

    def configure(self, spec: ManipulatorSpec) -> None:
        old = self.spec
        super().configure(spec)
        p, period = spec.setting("probability"), spec.setting("period")
        self.probability = None if p is None else float(p)
        self.period_ns = None if period is None else int(round(period * 1e9))
        duration = spec.setting("duration")
        self.duration_ns = self.sample_ns if duration is None else int(round(duration * 1e9))
        value = spec.setting("value")
        self.value = None if value is None else float(value)
        self.origin_ns = spec.start_ns or 0
        if old is None or old.setting("seed") != spec.setting("seed"):
            self.rng = np.random.default_rng(spec.setting("seed"))
            self.draws, self.k = [], 0
        if not hasattr(self, "last"):
            self.last = self.held = None
            self.drop = False

    def advance(self, now_ns: int) -> None:
        self.now_ns = now_ns
        self.held = self.last
        if self.probability is not None:
            if self.k >= len(self.draws):
                self.draws = self.rng.random(_BLOCK).tolist()
                self.k = 0
            self.drop = self.draws[self.k] < self.probability
            self.k += 1
        else:
            self.drop = (now_ns - self.origin_ns) % self.period_ns < self.duration_ns

    def __call__(self, x: float) -> float:
        y = x
        if self.active and self.drop:
            if self.value is not None:
                y = self.value
            elif self.held is not None:
                y = self.held
        self.last = y
        return y


class _Stuck(Stage):
    stateful = True

    def configure(self, spec: ManipulatorSpec) -> None:
        super().configure(spec)
        value = spec.setting("value")
        self.value = None if value is None else float(value)
        if not hasattr(self, "at"):
            self.at, self.stuck = None, 0.0

    def set_active(self, active: bool) -> None:
        self.active = active
        self.at = None  # capture again at the next sample

    def __call__(self, x: float) -> float:
        if not self.active:
            return x
        if self.value is not None:
            return self.value
        if self.at is None or self.at == self.now_ns:
            self.at, self.stuck = self.now_ns, x
        return self.stuck

    def advance(self, now_ns: int) -> None:
        self.now_ns = now_ns


_KINDS: dict[StageKind, type[Stage]] = {
    StageKind.DELAY: _Delay, StageKind.NOISE: _Noise, StageKind.QUANTIZE: _Quantize,
    StageKind.SATURATE: _Saturate, StageKind.BIAS: _Bias, StageKind.GAIN: _Gain,
    StageKind.RATE_LIMIT: _RateLimit, StageKind.DROPOUT: _Dropout, StageKind.STUCK: _Stuck,
    StageKind.OVERRIDE: _Override,
}


def make_stage(spec: ManipulatorSpec, sample_ns: int) -> Stage:
    """The stage of ``spec`` for an input receiving a value every ``sample_ns`` [ns]."""
    return _KINDS[spec.kind](spec, sample_ns)


# --------------------------------------------------------------------------------------
# chains and events
# --------------------------------------------------------------------------------------


class SignalChain(Manipulator):
    """The stages acting on one input, in order.

    Parameters
    ----------
    target : SignalTarget
        The input, its source and the stages (from
        :func:`~walkassist.cosim.scenario.check_scenario`).
    """

    def __init__(self, target: SignalTarget) -> None:
        self.target = target
        self.stages = [make_stage(s, target.sample_ns) for s in target.stages]
        self._stateful = [s for s in self.stages if s.stateful]
        self._now = -1
        self._sample = None
        self._next_change = -1
        self._announce: list[Stage] = []

    def apply(self, x: float) -> float:
        """The value the input receives when its source gives ``x`` (the algorithm calls
        it each time it hands the input a value)."""
        if self._sample != self._now:
            self._sample = now = self._now
            for s in self._stateful:
                s.advance(now)
        for s in self.stages:
            x = s(x)
        return x

    def simulation_initializing(self, writer: ValueWriter, time_ns: int) -> None:
        """Install the modifier and set the stages active as at ``time_ns``."""
        writer.modify_input(self.target.input, self.apply)
        self._now = -1  # the initialisation is a sample of its own, before the first step
        self.update(writer, time_ns, quiet=True)
        self._announce = [s for s in self.stages if s.active]
        self._next_change = time_ns  # the first step logs the stages active from the start

    def step_commencing(self, writer: ValueWriter, time_ns: int) -> None:
        """Note the time; start and stop the stages whose windows open or close."""
        self._now = time_ns
        if time_ns >= self._next_change >= 0:
            self.update(writer, time_ns)

    def update(self, writer: ValueWriter, time_ns: int, *, quiet: bool = False) -> None:
        """Set each stage active or not at ``time_ns``; log each change."""
        nxt = -1
        for s in self._announce:
            writer.log(EventLevel.INFO, "manipulator", f"started {s.spec.name} "
                       f"({s.spec.kind.value} on {self.target.input})")
        self._announce = []
        for s in self.stages:
            spec = s.spec
            active = (s.enabled and (spec.start_ns is None or time_ns >= spec.start_ns)
                      and (spec.stop_ns is None or time_ns < spec.stop_ns))
            if active != s.active:
                s.set_active(active)
                if not quiet:
                    writer.log(EventLevel.INFO, "manipulator",
                               f"{'started' if active else 'stopped'} {spec.name} "
                               f"({spec.kind.value} on {self.target.input})")
            for edge in (spec.start_ns, spec.stop_ns):
                if edge is not None and edge > time_ns and (nxt < 0 or edge < nxt):
                    nxt = edge
        self._next_change = nxt


class ScenarioEvents(Manipulator):
    """Apply a scenario's timed events at the steps that start at their times.

    Parameters
    ----------
    events : sequence of Event
    chains : sequence of SignalChain
        The chains whose stages ``start``, ``stop`` and ``retune`` events address by name.
    """

    def __init__(self, events: Sequence[Event], chains: Sequence[SignalChain] = ()) -> None:
        self._events = sorted(events, key=lambda e: e.time_ns)
        self._next = 0
        self._next_ns = self._events[0].time_ns if self._events else None
        self._ramps: list[list] = []
        self._early: list[Event] = []
        self._by_name: dict[str, list[tuple[SignalChain, Stage]]] = {}
        for chain in chains:
            for stage in chain.stages:
                self._by_name.setdefault(stage.spec.name, []).append((chain, stage))

    def simulation_initializing(self, writer: ValueWriter, time_ns: int) -> None:
        """Set the values of the set events at the start time before initialisation
        (FMI allows changing fixed parameters only then); they are logged at the first
        step."""
        self._early = []
        while (self._next < len(self._events) and self._events[self._next].time_ns <= time_ns
               and self._events[self._next].action is EventAction.SET):
            ev = self._events[self._next]
            writer.set_value(VariableId.parse(ev.target), ev.value)
            self._early.append(ev)
            self._next += 1
        self._next_ns = time_ns

    def step_commencing(self, writer: ValueWriter, time_ns: int) -> None:
        """Fire the events due at ``time_ns`` and move the ramps on."""
        if self._early:
            for ev in self._early:
                writer.log(EventLevel.INFO, "scenario", ev.describe())
            self._early = []
        if self._next_ns is not None and time_ns >= self._next_ns:
            while self._next < len(self._events) and self._events[self._next].time_ns <= time_ns:
                self._fire(writer, self._events[self._next], time_ns)
                self._next += 1
            self._next_ns = (self._events[self._next].time_ns
                             if self._next < len(self._events) else None)
        if self._ramps:
            for ramp in list(self._ramps):
                vid, t0, t1, a, b = ramp
                if time_ns >= t1:
                    writer.set_value(vid, b)
                    self._ramps.remove(ramp)
                    writer.log(EventLevel.INFO, "scenario", f"ramp of {vid} ended at {b!r}")
                else:
                    writer.set_value(vid, a + (b - a) * (time_ns - t0) / (t1 - t0))

    def _fire(self, writer: ValueWriter, ev: Event, time_ns: int) -> None:
        writer.log(EventLevel.INFO, "scenario", ev.describe())
        if ev.action is EventAction.SET:
            writer.set_value(VariableId.parse(ev.target), ev.value)
        elif ev.action is EventAction.RAMP:
            vid = VariableId.parse(ev.target)
            start = ev.start_value
            if start is None:
                start = writer.get_value(vid)
            writer.set_value(vid, float(start))
            self._ramps.append([vid, time_ns, time_ns + ev.duration_ns, float(start),
                                float(ev.value)])
        else:
            for chain, stage in self._by_name.get(ev.target, ()):
                if ev.action is EventAction.RETUNE:
                    own = {k: v for k, v in ev.settings if k in SETTINGS[stage.spec.kind]}
                    if own:
                        stage.retune(own)
                else:
                    stage.enabled = ev.action is EventAction.START
                    chain.update(writer, time_ns)


def scenario_manipulators(scenario: Scenario, targets: Sequence[SignalTarget]
                          ) -> list[Manipulator]:
    """The manipulators of a checked scenario: the events first (so that a stage started
    at a step acts in it), then one :class:`SignalChain` per manipulated input."""
    chains = [SignalChain(t) for t in targets]
    out: list[Manipulator] = []
    if scenario.events:
        out.append(ScenarioEvents(scenario.events, chains))
    return out + chains
