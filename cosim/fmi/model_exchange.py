"""Model Exchange FMUs as slaves: the master integrates their continuous states.

:class:`ModelExchangeSlave` is a :class:`~.slave.Slave` like any other: the algorithm
sets its inputs, calls :meth:`~ModelExchangeSlave.do_step` and reads its outputs, as for
a co-simulation FMU. Inside a step it does what an FMU's own co-simulation wrapper (or
fmpy's Model Exchange simulation) does: integrate the continuous states with a solver
(:mod:`.solvers`: CVODE or fixed-step Euler) from the start of the step to its end,
stopping at

- time events (the FMU's ``nextEventTime``; the solver never integrates past one),
- state events (a sign change of an event indicator, located by the solver: CVODE's
  root finding, to its tolerance),
- step events (``completedIntegratorStep`` asking for event mode),

and at each event entering event mode and iterating ``newDiscreteStates`` (FMI 2.0) /
``updateDiscreteStates`` (FMI 3.0) to a fixed point before continuing. The outputs are
those of the end of the step, after the events at that instant.

Inputs hold over a step (as for co-simulation FMUs). When a written value changed, the
solver starts again at the step (its history assumed a smooth right-hand side), and a
discrete input (an Integer, a Boolean, a discrete Real) is set in event mode, as FMI
requires, with an event iteration at the start of the next step.

One binding per FMI version implements the calls (:class:`~.fmi2.FMI2ModelExchange`,
:class:`~.fmi3.FMI3ModelExchange`); this module calls none itself.
"""

from __future__ import annotations

import abc
import ctypes
import json
import math
import struct
from dataclasses import dataclass
from enum import Enum
from typing import Sequence

from ...errors import FMICallError
from .description import SlaveDescription
from .slave import FMUBlock, FMUSlave
from .solvers import SolverError, SolverSpec, make_solver

__all__ = ["ModelExchangeSlave", "Mode"]

#: FMI status: discard (the solver may try again with a smaller step)
_DISCARD = 2
#: at most this many event iterations at one instant before it is an error
_MAX_EVENT_ITERATIONS = 100
#: times closer than this (relative, at least 1 s) are the same instant
_EPS = 1e-12


class Mode(Enum):
    """The FMI state of a Model Exchange instance, as far as the stepping needs it."""

    INITIALIZATION = "initialization"
    EVENT = "event"
    CONTINUOUS = "continuous time"


class MEBlock(FMUBlock):
    """A value block of a Model Exchange slave: a write that changes values tells the
    slave (the solver starts again; a discrete variable is written in event mode)."""

    __slots__ = ("_last", "_discrete")

    def __init__(self, slave: "ModelExchangeSlave", names: Sequence[str], type_: str,
                 values=None) -> None:
        super().__init__(slave, names, type_, values)
        self._last = None
        self._discrete = any(v.variability != "continuous" or v.type != "Real"
                             for v in map(slave.description.variable, names))

    def write(self) -> None:
        data = bytes(self.values)
        if data != self._last:
            self._last = data
            self._slave._written(self._discrete)
        super().write()


@dataclass(frozen=True)
class _SavedState:
    fmu: object
    mode: Mode
    next_event: float | None


class ModelExchangeSlave(FMUSlave):
    """A Model Exchange FMU instance stepped by the master (see the module docstring).

    A binding implements the ``_me_*`` calls and :meth:`rhs`/:meth:`indicators`.

    Parameters
    ----------
    name, description, unpack_dir
        As :class:`~.slave.FMUSlave`'s.
    solver : SolverSpec, optional
        How the states are integrated (default: CVODE with fmpy's settings).
    """

    def __init__(self, name: str, description: SlaveDescription, unpack_dir: str, *,
                 solver: SolverSpec | None = None) -> None:
        super().__init__(name, description, unpack_dir)
        self.solver_spec = solver or SolverSpec()
        self.mode = Mode.INITIALIZATION
        self.nx = self.nz = 0
        self.x = self.nominals = None
        self._solver = None
        self._restart = True
        self._next_event: float | None = None
        self._start_s = 0.0
        self._stop_s: float | None = None
        self._error: tuple[int, str] | None = None
        self._nominals_changed = False
        #: counts of the run (for the summary and the tests)
        self.events = {"time": 0, "state": 0, "step": 0, "input": 0}

    # -- the binding's calls ---------------------------------------------------------
    #: The FMI functions of the version by role: set_time, set_states, get_states,
    #: derivatives, indicators, nominals, enter_event_mode, enter_continuous_time_mode,
    #: completed_integrator_step.
    CALLS: dict[str, str]
    #: FMI 2.0's ``fmi2EventInfo`` structure (None in FMI 3.0)
    EVENT_INFO = None

    @abc.abstractmethod
    def _me_counts(self) -> tuple[int, int]:
        """(number of continuous states, number of event indicators)."""

    @abc.abstractmethod
    def _me_update_discrete_states(self) -> tuple[bool, bool, bool, float | None]:
        """One event iteration: (more needed, terminate, continuous states changed (values
        or nominals), next event time or None)."""

    def _bind_step(self) -> None:
        fns, calls = self._fmu._functions, self.CALLS
        self._comp = self._fmu.component
        self._f_time, self._f_set_x, self._f_dx, self._f_z = (
            fns[calls[k]] for k in ("set_time", "set_states", "derivatives", "indicators"))
        self._flags = (ctypes.c_bool(), ctypes.c_bool()) if self.PREFIX == "fmi3" else \
            (ctypes.c_int(), ctypes.c_int())
        self._event_info = self.EVENT_INFO() if self.EVENT_INFO else None

    def _me_call(self, role: str, *args) -> None:
        """The FMI function of ``role`` (:attr:`CALLS`) on this instance, checked."""
        self._me_call_named(self.CALLS[role], *args)

    def _me_call_named(self, name: str, *args) -> None:
        status = self._fmu._functions[name](self._comp, *args)
        if status:
            self._check(status, name)

    def _me_get_states(self, x) -> None:
        if self.nx:
            self._me_call("get_states", x, self.nx)

    def _me_set_states(self, x) -> None:
        if self.nx:
            self._me_call("set_states", x, self.nx)

    def _me_set_time(self, t: float) -> None:
        self._me_call("set_time", t)

    def _me_nominals(self, out) -> None:
        if self.nx:
            self._me_call("nominals", out, self.nx)

    def _me_enter_event_mode(self) -> None:
        self._me_call("enter_event_mode")

    def _me_enter_continuous_time_mode(self) -> None:
        self._me_call("enter_continuous_time_mode")

    def _me_completed_integrator_step(self) -> tuple[bool, bool]:
        """(enter event mode, terminate simulation) after an accepted solver step."""
        if not self.description.needs_completed_integrator_step:
            return False, False
        event, terminate = self._flags
        self._me_call("completed_integrator_step", True, ctypes.byref(event),
                      ctypes.byref(terminate))
        return bool(event.value), bool(terminate.value)

    def _ok(self, status: int, role: str) -> int:
        """0 for OK (a warning logged), else what the solver is told (:meth:`_failed`)."""
        if not status:
            return 0
        if status == 1:
            self._check(status, self.CALLS[role])
            return 0
        return self._failed(status, self.CALLS[role])

    def rhs(self, t: float, x, dx) -> int:
        """Set ``t`` and the states ``x``, read the derivatives into ``dx`` (ctypes
        pointers); 0, 1 (discarded: try a smaller step) or -1 (failed, raised once the
        solver returns). Called by the solver."""
        c, ok = self._comp, self._ok
        return (ok(self._f_time(c, t), "set_time") or ok(self._f_set_x(c, x, self.nx), "set_states")
                or ok(self._f_dx(c, dx, self.nx), "derivatives"))

    def indicators(self, t: float, x, z) -> int:
        """Set ``t`` (and ``x`` unless None), read the event indicators into ``z``; as
        :meth:`rhs`."""
        c, ok = self._comp, self._ok
        return (ok(self._f_time(c, t), "set_time")
                or (x is not None and self.nx and ok(self._f_set_x(c, x, self.nx), "set_states"))
                or ok(self._f_z(c, z, self.nz), "indicators"))

    def _failed(self, status: int, fmi_name: str) -> int:
        """What :meth:`rhs`/:meth:`indicators` return for a status other than OK or
        warning (the error is raised once the solver returns)."""
        if status == _DISCARD:
            return 1
        self._error = (status, fmi_name)
        return -1

    # -- lifecycle -------------------------------------------------------------------
    def block(self, names: Sequence[str], type_: str, *, values=None) -> MEBlock:
        return MEBlock(self, names, type_, values)

    def enter_initialization(self, start_time_s: float, stop_time_s: float | None = None) -> None:
        self._start_s, self._stop_s = start_time_s, stop_time_s
        super().enter_initialization(start_time_s, stop_time_s)

    def exit_initialization(self) -> None:
        """Leave initialisation mode, iterate the initial event, enter continuous-time
        mode and set up the solver."""
        super().exit_initialization()
        self.mode = Mode.EVENT
        self.nx, self.nz = self._me_counts()
        self.x = (ctypes.c_double * max(self.nx, 1))()
        self.nominals = (ctypes.c_double * max(self.nx, 1))()
        if self._event_iteration(self._start_s):
            raise FMICallError("the model asked to terminate during its initial event "
                               "iteration", function=f"{self.PREFIX}NewDiscreteStates"
                               if self.PREFIX == "fmi2" else "fmi3UpdateDiscreteStates",
                               status="terminate", component=self.name, time=self._start_s)
        self._me_get_states(self.x)
        self._me_nominals(self.nominals)
        self._restart = True

    def _written(self, discrete: bool) -> None:
        """A block wrote changed values (see :class:`MEBlock`)."""
        self._restart = True
        if discrete and self.mode is Mode.CONTINUOUS:
            self._me_enter_event_mode()
            self.mode = Mode.EVENT
            self.events["input"] += 1

    def _event_iteration(self, t: float) -> bool:
        """In event mode at ``t``: iterate to a fixed point, enter continuous-time mode.
        Returns whether the model asks to terminate."""
        for _ in range(_MAX_EVENT_ITERATIONS):
            more, terminate, changed, nxt = self._me_update_discrete_states()
            self._nominals_changed |= changed
            if terminate:
                return True
            if not more:
                break
        else:
            raise FMICallError(f"no fixed point after {_MAX_EVENT_ITERATIONS} event "
                               "iterations", function="event iteration", status="error",
                               component=self.name, time=t)
        self._next_event = nxt
        self._me_enter_continuous_time_mode()
        self.mode = Mode.CONTINUOUS
        self._restart = True
        return False

    def _event(self, t: float) -> bool:
        """An event at ``t`` (states and time set): event mode, iteration. True: the
        model asks to terminate."""
        self._me_enter_event_mode()
        self.mode = Mode.EVENT
        return self._event_iteration(t)

    def _start_solver(self, t: float) -> None:
        self._me_get_states(self.x)
        if self._nominals_changed and self._solver is not None:
            self._me_nominals(self.nominals)  # the tolerances follow them, as fmpy's
            self._solver.set_nominals(self.nominals)
        self._nominals_changed = False
        if self._solver is None:
            length = None if self._stop_s is None else self._stop_s - self._start_s
            self._solver = make_solver(self.solver_spec, self, t, self.x, self.nominals,
                                       comm_step=self._comm_step, length=length)
        self._solver.reset(t)
        self._restart = False

    def do_step(self, time_s: float, step_s: float) -> bool:
        """Integrate from ``time_s`` over ``step_s`` [s], through the events on the way
        (module docstring). ``True`` when the model asks to terminate (at
        :attr:`terminate_time_s`)."""
        self.time_s = time_s
        t_end = time_s + step_s
        self._comm_step = step_s
        if self.mode is Mode.CONTINUOUS and not self._restart and self._next_event is None:
            # the common step: no event due, the solver goes on where it was
            t, root, step_event, terminate = self._advance(t_end, math.inf)
            if not (root or step_event or terminate) and t_end - t <= _EPS * max(1.0, t_end):
                self.time_s = time_s
                return False
            return self._step_events(time_s, t_end, t, root, step_event, terminate)
        return self._step_events(time_s, t_end, time_s, False, False, False)

    def _advance(self, t_out: float, stop: float) -> tuple[float, bool, bool, bool]:
        """One call of the solver towards ``t_out`` (never past ``stop``); the model left
        at the time and states reached. (time reached, state event, step event,
        terminate)."""
        solver = self._solver
        solver.stop_at(stop)
        try:
            t, root = solver.step(t_out)
        except SolverError as err:
            self._raise_pending()
            raise FMICallError(f"{err}", function="solver", status="error",
                               component=self.name, time=self.time_s) from None
        if self._error is not None:
            self._raise_pending()
        self.time_s = t
        c = self._comp
        status = self._f_time(c, t)
        if status:
            self._check(status, self.CALLS["set_time"])
        if self.nx:
            status = self._f_set_x(c, self.x, self.nx)
            if status:
                self._check(status, self.CALLS["set_states"])
        step_event, terminate = self._me_completed_integrator_step()
        return t, root, step_event, terminate

    def _step_events(self, time_s: float, t_end: float, t: float, root: bool,
                     step_event: bool, terminate: bool) -> bool:
        """The rest of a step from ``t``, where the solver stopped (for the reasons
        given), through its events."""
        eps = _EPS * max(1.0, abs(t_end))
        if self._stopped_for(t, root, step_event, terminate):
            return True
        if self.mode is Mode.EVENT:  # a discrete input was written
            self._me_set_time(t)
            if self._event_iteration(t):
                return self._terminated_at(t)
        while True:
            if self._next_event is not None and self._next_event <= t + eps:
                self.events["time"] += 1
                if self._event(t):
                    return self._terminated_at(t)
            if t_end - t <= eps:
                break
            if self._restart:
                self._start_solver(t)
            nxt = self._next_event
            bounded = nxt is not None and nxt < t_end - eps
            t, root, step_event, terminate = self._advance(
                nxt if bounded else t_end, nxt if bounded else math.inf)
            if self._stopped_for(t, root, step_event, terminate):
                return True
        self.time_s = time_s
        return False

    def _stopped_for(self, t: float, root: bool, step_event: bool, terminate: bool) -> bool:
        """Where the solver stopped at ``t``: the model asks to terminate (True), or a
        state or step event is handled there."""
        if terminate:
            return self._terminated_at(t)
        if root or step_event:
            self.events["state" if root else "step"] += 1
            if self._event(t):
                return self._terminated_at(t)
        return False

    def _raise_pending(self) -> None:
        if self._error is not None:
            status, name = self._error
            self._error = None
            self._raise(status, name)

    def _terminated_at(self, t: float) -> bool:
        self.terminate_time_s = t
        return True

    def get_state(self) -> "_SavedState":
        """The FMU's state with the stepping's own (mode, next time event). The solver
        starts again here, as it will from the restored state: a run that goes on and
        one restored from this state take the same steps."""
        self._restart = True
        return _SavedState(super().get_state(), self.mode, self._next_event)

    def set_state(self, state: "_SavedState") -> None:
        """Restore a saved state; the solver starts again from it."""
        super().set_state(state.fmu)
        self.mode, self._next_event = state.mode, state.next_event
        self._restart = True

    def free_state(self, state: "_SavedState") -> None:
        super().free_state(state.fmu)

    def serialize_state(self, state: "_SavedState") -> bytes:
        """The FMU's serialised state after the stepping's own (a uint32 length, then
        JSON ``[mode, next time event]``)."""
        head = json.dumps([state.mode.value, state.next_event]).encode()
        return struct.pack("<I", len(head)) + head + super().serialize_state(state.fmu)

    def deserialize_state(self, data: bytes) -> "_SavedState":
        """A state of :meth:`serialize_state`'s bytes."""
        (n,) = struct.unpack_from("<I", data)
        mode, next_event = json.loads(bytes(data[4:4 + n]))
        return _SavedState(super().deserialize_state(bytes(data[4 + n:])), Mode(mode),
                           next_event)

    def close(self) -> None:
        if self._solver is not None:
            self._solver.close()
            self._solver = None
        super().close()
