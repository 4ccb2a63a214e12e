"""The execution: owns the slaves, the algorithm, the observers and the manipulators,
and drives integer-nanosecond time.

Lifecycle, in this order::

    with Execution(system, observers=[...]) as ex:   # loads and checks (setup)
        ex.initialize()
        while not ex.finished:
            ex.step()
    # leaving the block ends the run, tells the observers, closes them, frees the FMUs

:meth:`Execution.run` does the loop. A step is only: manipulators'
``step_commencing``, the algorithm's ``do_step``, advance time, observers'
``step_complete``. The run stops at the stop time or when the stop signal (a Boolean
output the system names, e.g. ``plant.done``) turns true.

Checkpoints (``checkpoint_every_ns``): after the step ending at each multiple of the
period the execution takes a :class:`~walkassist.recording.format.Checkpoint` (every
FMU's serialised state, the algorithm's values, the manipulators' and the observers'
state; :meth:`Execution.checkpoint`) and hands it to the observers (the MCAP logger
stores it in the recording). ``resume=checkpoint`` initialises the slaves as usual,
then restores the checkpoint's states and continues from its time, exactly as the
run it was taken from would have; ``branch=True`` restores the slaves and the
algorithm but keeps this execution's own manipulators and events (started at the
checkpoint's time) and applies its tunable parameters there (a study's variant).
"""

from __future__ import annotations

import hashlib
import io
import logging
import pickle
import shutil
import tempfile
from enum import StrEnum
from pathlib import Path
from typing import Any, Callable, Sequence

from ..errors import (ConfigurationError, FMICallError, FMUError, ParameterError,
                      SimulationError, WalkassistError)
from ..recording.format import Checkpoint
from .algorithm import Algorithm, CouplingPlan, FixedStepAlgorithm, LoopSolver, plan_coupling
from .fmi.description import SlaveDescription, describe_fmu
from .fmi.importer import load_slave
from .fmi.slave import Slave
from .isolation.master import IsolatedSlave, load_isolated_slave
from .manipulator import Manipulator, scenario_manipulators
from .observer import ComponentInfo, EventLevel, Observer, ns_to_s, s_to_ns, values_reader
from .scenario import Scenario, check_scenario
from .ssp.checks import check_bounds, check_system
from .ssp.reader import parse_value
from .ssp.system import Connection, System, VariableId
from .ssp.units import connection_conversions, connector_unit

__all__ = ["StopReason", "Execution"]

_log = logging.getLogger(__name__)


class StopReason(StrEnum):
    """Why a run ended (the values are what the recording and the summaries say)."""

    STOP_TIME = "stop_time"
    STOP_SIGNAL = "stop_signal"
    TERMINATED = "terminated"


class Execution:
    """One run of a system. A context manager; closing twice is safe.

    Parameters
    ----------
    system : System
    observers : sequence of Observer
        Told of every event; closed by the execution.
    manipulators : sequence of Manipulator
    algorithm : Algorithm or str, optional
        Default: the system's.
    step_size_ns : int, optional
        Communication step [ns]; default the system's.
    stop_time_ns : int, optional
        [ns]; default the system's stop time.
    scenario : str, optional
        Name of the scenario (for observers).
    events : Scenario, optional
        Signal manipulators and timed events (:mod:`.scenario`), checked against the
        system when it loads (every problem at once) and run as manipulators after
        ``manipulators``.
    checkpoint_every_ns : int, optional
        Take a checkpoint after the step ending at every multiple of this period [ns]
        of simulation time (from the start); every FMU must be able to serialise its
        state. Default none.
    resume : Checkpoint, optional
        Continue from this checkpoint (of a run of the same system and FMUs).
    branch : bool, default False
        With ``resume``: keep this execution's manipulators, events (they start at the
        checkpoint's time; none may act before it) and tunable parameters (applied at
        the checkpoint's time; a fixed parameter may not differ) instead of the
        checkpoint's.
    """

    def __init__(self, system: System, *, observers: Sequence[Observer] = (),
                 manipulators: Sequence[Manipulator] = (),
                 algorithm: Algorithm | str | None = None, step_size_ns: int | None = None,
                 stop_time_ns: int | None = None, scenario: str | None = None,
                 extra_warnings: Sequence[str] = (),
                 events: Scenario | None = None,
                 loop_solver: LoopSolver | str = LoopSolver.FIXED_POINT,
                 checkpoint_every_ns: int | None = None,
                 resume: Checkpoint | None = None, branch: bool = False) -> None:
        self.system = system
        self.system_path = system.path
        self.scenario = scenario
        self.observers = list(observers)
        self.manipulators = list(manipulators)
        self.algorithm_kind = Algorithm.parse(algorithm or system.algorithm)
        self.loop_solver = LoopSolver.parse(loop_solver)
        self.step_size_ns = (s_to_ns(system.step_size) if step_size_ns is None
                             else int(step_size_ns))
        if self.step_size_ns <= 0:
            raise ConfigurationError("the step size must be positive")
        self.start_time_ns = s_to_ns(system.start_time)
        if stop_time_ns is None and system.stop_time is not None:
            stop_time_ns = s_to_ns(system.stop_time)
        if stop_time_ns is None:
            raise ConfigurationError("no stop time: give one (--stop-time) or set "
                                     "DefaultExperiment/@stopTime", path=system.path)
        self.stop_time_ns = int(stop_time_ns)
        if self.stop_time_ns <= self.start_time_ns:
            raise ConfigurationError("the stop time must be after the start time")
        self.time_ns = self.start_time_ns
        self.n_steps = 0
        self.stop_reason: StopReason | None = None
        self.finished = False
        self.warnings: list[str] = list(extra_warnings)
        self.components: dict[str, ComponentInfo] = {}
        self.parameters: dict[str, Any] = {}
        self.descriptions: dict[str, SlaveDescription] = {}
        self.slaves: dict[str, Slave] = {}
        self.plan: CouplingPlan | None = None
        self.algorithm: FixedStepAlgorithm | None = None
        self._tmp = tempfile.mkdtemp(prefix="walkassist-run-")
        self._closed = False
        self._ended = False
        self._initialized = False
        self._stop_slot = None
        self._value_cache: dict[str, list] = {}
        self._cache_time = -1
        self.events = events or None
        #: JSON-ready manipulators and events of the run (provenance), or None
        self.manipulation = None if self.events is None else self.events.record()
        self._held: dict[VariableId, Any] = {}
        if checkpoint_every_ns is not None and int(checkpoint_every_ns) <= 0:
            raise ConfigurationError("the checkpoint period must be positive")
        self.checkpoint_every_ns = None if checkpoint_every_ns is None else int(checkpoint_every_ns)
        self._next_checkpoint_ns: int | None = None
        self.resume_from = resume
        self.branch = bool(branch)
        if self.branch and resume is None:
            raise ConfigurationError("a branch needs a checkpoint to start from")
        if resume is not None and not (self.start_time_ns < resume.time_ns < self.stop_time_ns):
            raise ConfigurationError(f"the checkpoint at t = {resume.time_ns * 1e-9:g} s is "
                                     "not inside this run's time", path=resume.source)
        self._fmu_sha256: dict[str, str] = {}
        self._quiet = False
        try:
            self._setup()
        except BaseException:
            self._ended = self._closed = True
            self._close_observers()
            self._free()
            raise

    # -- setup ----------------------------------------------------------------------
    def _setup(self) -> None:
        system = self.system
        problems: list[WalkassistError] = []
        for comp in system.components:
            try:
                self.descriptions[comp.name] = describe_fmu(
                    comp.source, component=comp.name, implementation=comp.implementation)
            except FMUError as err:
                problems.append(err)
        if len(problems) == 1:
            raise problems[0]
        if problems:
            raise FMUError(f"{len(problems)} FMUs cannot be used", path=system.path,
                           problems=[str(p) for p in problems])
        check_system(system, self.descriptions)
        check_bounds(system, self.descriptions)  # before instantiating
        conversions = connection_conversions(system, self.descriptions)
        for c, (factor, offset) in conversions.items():
            units = [connector_unit(system, self.descriptions, vid) for vid in (c.start, c.end)]
            self.warnings.append(f"{c.start} -> {c.end}: {units[0]} converted to {units[1]} "
                                 f"(x {factor:.12g}" + (f" + {offset:.12g})" if offset else ")"))
        self.plan = plan_coupling(system, self.descriptions)
        self.warnings.extend(self.plan.messages())
        self.notes: list[str] = self.plan.notes()
        for comp in system.components:
            unpack_dir = str(Path(self._tmp) / comp.name)
            if comp.isolated:  # the workers start at once; their answers come later
                self.slaves[comp.name] = load_isolated_slave(
                    comp.name, self.descriptions[comp.name], unpack_dir=unpack_dir,
                    step_timeout=comp.step_timeout, solver=comp.solver)
            else:
                self.slaves[comp.name] = load_slave(
                    comp.name, self.descriptions[comp.name], unpack_dir=unpack_dir,
                    solver=comp.solver)
        params = system.parameter_map()
        by_comp: dict[str, dict[str, Any]] = {}
        for vid, p in params.items():
            v = self.descriptions[vid.component].variable(vid.variable)
            by_comp.setdefault(vid.component, {})[vid.variable] = parse_value(
                v.fmi_type, p.value, shape=v.shape)
            self.parameters[str(vid)] = by_comp[vid.component][vid.variable]
        for name, values in by_comp.items():
            try:
                self.slaves[name].set_values(values)
            except FMICallError as err:  # the FMU rejected a value: bad input
                raise ParameterError(
                    f"the FMU rejected a parameter value: {err.message}",
                    path=self.descriptions[name].path, component=name,
                    variable=next(iter(values)) if len(values) == 1 else None) from err
        self.algorithm = FixedStepAlgorithm(system, self.slaves, self.plan,
                                            algorithm=self.algorithm_kind,
                                            step_size_ns=self.step_size_ns,
                                            conversions=conversions,
                                            loop_solver=self.loop_solver)
        for comp in system.components:
            d = self.descriptions[comp.name]
            names = self.algorithm.observed_names(comp.name)
            self.components[comp.name] = ComponentInfo(
                name=comp.name, fmu_path=d.path, model_name=d.model_name,
                fmi_version=d.fmi_version, guid=d.guid, generation_tool=d.generation_tool,
                variables=tuple(d.variable(n).info() for n in names))
        if system.stop_signal is not None:
            self._stop_slot = self.algorithm.value_slot(system.stop_signal)
        if self.events is not None:
            targets = check_scenario(
                self.events, connections=system.connections, step_size_ns=self.step_size_ns,
                start_time_ns=self.start_time_ns, stop_time_ns=self.stop_time_ns,
                step_multiples=self.step_multiples, path=system.path,
                variables={n: {v.name: v for v in d.variables}
                           for n, d in self.descriptions.items()})
            self.manipulators.extend(scenario_manipulators(self.events, targets))
        if self.checkpoint_every_ns is not None or self.resume_from is not None:
            self._check_checkpoints()
        for slave in self.slaves.values():  # the workers have loaded meanwhile: wait here
            if isinstance(slave, IsolatedSlave):
                slave.sync()

    def _check_checkpoints(self) -> None:
        """Every FMU can serialise its state, and a checkpoint to resume from is of
        these FMUs; every problem at once."""
        problems = [f"{name}: the FMU cannot serialise its state (canSerializeFMUstate "
                    "is not true): no checkpoints"
                    for name, d in self.descriptions.items() if not d.can_serialize_state]
        for comp in self.system.components:
            self._fmu_sha256[comp.name] = _fmu_sha256(self.descriptions[comp.name].path)
        cp = self.resume_from
        if cp is not None:
            if set(cp.states) != set(self.slaves):
                problems.append(f"the checkpoint holds the components {sorted(cp.states)}, "
                                f"this system {sorted(self.slaves)}")
            else:
                problems += [f"{name}: not the FMU the checkpoint was taken with (SHA-256 "
                             f"{cp.fmus.get(name, '?')[:12]}..., this one "
                             f"{sha[:12]}...)" for name, sha in self._fmu_sha256.items()
                             if cp.fmus.get(name) != sha]
            if self.branch and self.events is not None:
                problems += _early_actions(self.events, cp.time_ns)
        if len(problems) == 1:
            raise ConfigurationError(problems[0], path=self.system.path
                                     if cp is None else cp.source)
        if problems:
            raise ConfigurationError("cannot checkpoint or resume this run",
                                     path=self.system.path if cp is None else cp.source,
                                     problems=problems)

    # -- the view -------------------------------------------------------------------
    @property
    def coupling_order(self) -> tuple[str, ...]:
        """The component names in the order the algorithm steps them (see
        :class:`.observer.ExecutionView`)."""
        return self.algorithm.order

    @property
    def step_multiples(self) -> dict[str, int]:
        """Communication steps per step of each component (see
        :class:`.observer.ExecutionView`)."""
        return {c.name: c.step_multiple for c in self.system.components}

    @property
    def connections(self) -> tuple[Connection, ...]:
        """The system's connections (see :class:`.observer.ExecutionView`)."""
        return tuple(self.system.connections)

    def values(self, component: str) -> Sequence[Any]:
        """Current observed values of ``component`` (see :class:`ExecutionView`)."""
        if self._cache_time != self.time_ns:
            self._value_cache.clear()
            self._cache_time = self.time_ns
        vals = self._value_cache.get(component)
        if vals is None:
            vals = self._value_cache[component] = self.algorithm.values(component)
        return vals

    def reader(self, component: str, names: Sequence[str]) -> Callable[[], tuple]:
        """A function returning the current values of ``names`` of ``component``
        (see :class:`ExecutionView`)."""
        return (self.algorithm.reader(component, names)
                or values_reader(self, component, names))

    def fingerprint(self, component: str, names: Sequence[str]) -> Callable[[], bytes] | None:
        """Bytes that change exactly when a value of ``names`` changes, or None (see
        :class:`ExecutionView`)."""
        return self.algorithm.fingerprint(component, names)

    def value(self, variable: VariableId | str) -> Any:
        """Current value of one observed variable."""
        vid = VariableId.parse(variable) if isinstance(variable, str) else variable
        names = self.algorithm.observed_names(vid.component)
        return self.values(vid.component)[names.index(vid.variable)]

    def set_value(self, variable: VariableId, value: Any) -> None:
        """Set a parameter or input (for manipulators)."""
        v = self.descriptions[variable.component].variable(variable.variable)
        if v is None:
            raise ConfigurationError("unknown variable", component=variable.component,
                                     variable=variable.variable)
        held = self._held.get(variable)
        if held is not None:  # a manipulated unconnected input: its modifier reads this
            held[0] = parse_value(v.fmi_type, value, shape=v.shape)
            return
        self.slaves[variable.component].set_values(
            {variable.variable: parse_value(v.fmi_type, value, shape=v.shape)})

    def get_value(self, variable: VariableId) -> Any:
        """The current value of a variable (for manipulators): the value set on a
        manipulated unconnected input, else the slave's."""
        held = self._held.get(variable)
        if held is not None:
            return held[0]
        return self.slaves[variable.component].get_values([variable.variable])[variable.variable]

    def modify_input(self, variable: VariableId, modify: Callable[[float], float]) -> None:
        """The Real input ``variable`` receives ``modify(value)`` from now on (for
        manipulators; see :meth:`.algorithm.FixedStepAlgorithm.modify_input`)."""
        v = self.descriptions[variable.component].variable(variable.variable)
        initial = self.parameters.get(str(variable), v.start)
        held = self.algorithm.modify_input(
            variable, modify, initial=parse_value("Real", 0.0 if initial is None else initial))
        if held is not None:
            self._held[variable] = held

    def log(self, level: int, source: str, message: str) -> None:
        """Report an event at the current time to the observers (for manipulators)."""
        self._emit(level, source, message)

    # -- running --------------------------------------------------------------------
    def _emit(self, level: int, source: str, message: str) -> None:
        if self._quiet:  # a resumed run's setup: the recording has these already
            return
        for obs in self.observers:
            obs.event_logged(self.time_ns, level, source, message)

    def _drain_messages(self) -> None:
        for slave in self.slaves.values():
            if slave.messages:
                msgs, slave.messages = slave.messages, []
                for level, text in msgs:
                    self._emit(level, slave.name, text)

    def initialize(self) -> None:
        """Initialise the slaves and tell the observers (a resumed run: then restore the
        checkpoint's states)."""
        cp = self.resume_from
        try:
            self._quiet = cp is not None
            for m in self.manipulators:
                m.simulation_initializing(self, cp.time_ns if self.branch
                                          else self.start_time_ns)
            self.algorithm.initialize(self.start_time_ns, self.stop_time_ns)
            self._initialized = True
            # every parameter's value: the applied ones and the FMUs' own defaults
            all_params: dict[str, Any] = {}
            for comp in self.system.components:
                names = [v.name for v in self.descriptions[comp.name].by_causality("parameter")]
                if names:
                    for n, val in self.slaves[comp.name].get_values(names).items():
                        all_params[f"{comp.name}.{n}"] = val
            all_params.update(self.parameters)
            self.parameters = all_params
            self._drain_messages()
            observer_states: dict = {}
            if cp is not None:
                observer_states = self._restore(cp)
                self._quiet = False
                for key, obs in self._observer_keys():
                    obs.resumed(self, cp, observer_states.get(key))
            if self.checkpoint_every_ns is not None:
                every = self.checkpoint_every_ns
                self._next_checkpoint_ns = self.start_time_ns + every * (
                    (self.time_ns - self.start_time_ns) // every + 1)
            for obs in self.observers:
                obs.simulation_initialized(self, self.time_ns)
            if cp is None:
                for w in self.warnings:
                    self._emit(EventLevel.WARNING, "master", w)
                for n in self.notes:
                    self._emit(EventLevel.INFO, "master", n)
        except BaseException as err:
            self._quiet = False
            self._end(err)
            raise

    def step(self) -> None:
        """One communication step: manipulators, algorithm, advance time, observers."""
        t = self.time_ns
        for m in self.manipulators:
            m.step_commencing(self, t)
        terminate = self.algorithm.do_step(t)
        self.n_steps += 1
        self.time_ns = self._terminate_time_ns(t) if terminate else t + self.step_size_ns
        for obs in self.observers:
            obs.step_complete(self, self.time_ns - t, self.time_ns)
        if self._stop_slot is not None:
            arr, j = self._stop_slot
            if arr[j]:
                self.finished, self.stop_reason = True, StopReason.STOP_SIGNAL
        if terminate and not self.finished:
            self.finished, self.stop_reason = True, StopReason.TERMINATED
        if self.time_ns + self.step_size_ns // 2 >= self.stop_time_ns and not self.finished:
            self.finished, self.stop_reason = True, StopReason.STOP_TIME
        if (self._next_checkpoint_ns is not None and self.time_ns >= self._next_checkpoint_ns
                and not self.finished):
            self._next_checkpoint_ns += self.checkpoint_every_ns * (
                (self.time_ns - self._next_checkpoint_ns) // self.checkpoint_every_ns + 1)
            self._drain_messages()  # the step's log messages go before the checkpoint
            cp = self.checkpoint()
            for obs in self.observers:
                obs.checkpoint_saved(self, cp)

    # -- checkpoints ----------------------------------------------------------------
    def _observer_keys(self):
        """(key, observer): the key names an observer's state in a checkpoint (its
        class, numbered among the observers of that class)."""
        seen: dict[str, int] = {}
        for obs in self.observers:
            name = type(obs).__name__
            seen[name] = seen.get(name, 0) + 1
            yield f"{name}:{seen[name]}", obs

    def checkpoint(self) -> Checkpoint:
        """The whole state of the run now, between two steps (see the module docstring):
        every FMU's serialised state (``get``, ``serialize``, ``free``) and the master's."""
        states = {}
        for name, slave in self.slaves.items():
            state = slave.get_state()
            try:
                states[name] = slave.serialize_state(state)
            finally:
                slave.free_state(state)
        master = {
            "time_ns": self.time_ns, "n_steps": self.n_steps,
            "step_size_ns": self.step_size_ns, "algorithm": self.algorithm.save_state(),
            "held": {str(vid): held[0] for vid, held in self._held.items()},
            "parameters": self.parameters,
            "manipulators": _dump_objects(self.manipulators),
            "observers": {key: obs.checkpoint_state() for key, obs in self._observer_keys()},
        }
        return Checkpoint(time_ns=self.time_ns, n_steps=self.n_steps,
                          fmus=dict(self._fmu_sha256), states=states,
                          master=pickle.dumps(master, protocol=pickle.HIGHEST_PROTOCOL))

    def _restore(self, cp: Checkpoint) -> dict:
        """Restore a checkpoint into the initialised slaves and the master; returns the
        observers' states."""
        try:
            master = pickle.loads(cp.master)
        except Exception as err:
            raise ConfigurationError(f"the checkpoint's master state cannot be read ({err})",
                                     path=cp.source) from err
        if master["step_size_ns"] != self.step_size_ns:
            raise ConfigurationError(
                f"the checkpoint was taken with steps of {master['step_size_ns'] * 1e-9:g} s, "
                f"this run's are {self.step_size_ns * 1e-9:g} s", path=cp.source)
        for name, data in cp.states.items():
            slave = self.slaves[name]
            state = slave.deserialize_state(data)
            try:
                slave.set_state(state)
            finally:
                slave.free_state(state)
        self.algorithm.restore_state(master["algorithm"])
        self.time_ns, self.n_steps = master["time_ns"], master["n_steps"]
        self._cache_time = -1
        for slave in self.slaves.values():  # what re-initialising said is recorded already
            slave.messages = []
        if self.branch:
            self._apply_branch_parameters(master["parameters"], cp)
        else:
            for vid, held in self._held.items():
                held[0] = master["held"].get(str(vid), held[0])
            _load_objects(self.manipulators, master["manipulators"])
        return master["observers"]

    def _apply_branch_parameters(self, base: dict, cp: Checkpoint) -> None:
        """A branch: this run's parameters that differ from the checkpoint's run's, set
        at the checkpoint's time (tunable ones; a fixed one is an error)."""
        changed: dict[str, dict[str, Any]] = {}
        problems = []
        for key, value in self.parameters.items():
            if key in base and base[key] == value:
                continue
            vid = VariableId.parse(key)
            v = self.descriptions[vid.component].variable(vid.variable)
            if v.variability != "tunable":
                problems.append(f"{key}: a {v.variability} parameter cannot change at a "
                                f"branch ({base.get(key)!r} in the checkpoint's run, "
                                f"{value!r} here)")
            else:
                changed.setdefault(vid.component, {})[vid.variable] = value
        if problems:
            raise ConfigurationError(problems[0] if len(problems) == 1 else
                                     "parameters that cannot change at a branch",
                                     path=cp.source,
                                     problems=problems if len(problems) > 1 else None)
        for name, values in changed.items():
            self.slaves[name].set_values(values)

    def _terminate_time_ns(self, t: int) -> int:
        """The end of a step from ``t`` [ns] in which a slave asked to terminate: the
        earliest time a slave asked at, within the step (a step shortened to it)."""
        end = t + self.step_size_ns
        for slave in self.slaves.values():
            if slave.terminate_time_s is not None:
                end = min(end, max(t, s_to_ns(slave.terminate_time_s)))
                self._emit(EventLevel.INFO, slave.name, "asks to terminate the simulation "
                           f"at t = {slave.terminate_time_s:.9g} s")
        return end

    def run(self, *, progress: Callable[[int, int], None] | None = None,
            progress_every: int = 50) -> str:
        """Initialise and step to the end; return the :class:`StopReason`.

        Parameters
        ----------
        progress : callable(time_ns, stop_time_ns), optional
            Called every ``progress_every`` steps.
        """
        try:
            if not self._initialized:
                self.initialize()
            step = self.step
            drain = self._drain_messages
            slaves = list(self.slaves.values())
            k = 0
            while not self.finished:
                step()
                k += 1
                for s in slaves:
                    if s.messages:
                        drain()
                        break
                if progress is not None and k % progress_every == 0:
                    progress(self.time_ns, self.stop_time_ns)
            if progress is not None:
                progress(self.time_ns, self.stop_time_ns)
            for s in slaves:
                s.terminate()
            self._drain_messages()
        except BaseException as err:
            try:
                self._drain_messages()
            except Exception:  # pragma: no cover
                pass
            self._end(err)
            raise
        self._end(None)
        return self.stop_reason

    # -- ending ---------------------------------------------------------------------
    def _end(self, error: BaseException | None) -> None:
        if self._ended:
            return
        self._ended = True
        for obs in self.observers:
            try:
                obs.simulation_ended(self, self.time_ns, error)
            except Exception as err:  # an observer failing must not hide the run's error
                _log.warning("observer %r failed in simulation_ended: %s", obs, err)
                if error is None:
                    error = err
                    self._close_observers()
                    raise
        self._close_observers()

    def _close_observers(self) -> None:
        for obs in self.observers:
            try:
                obs.close()
            except Exception as err:  # pragma: no cover
                _log.warning("observer %r failed to close: %s", obs, err)

    def _free(self) -> None:
        for slave in self.slaves.values():  # isolated ones: all their workers end at once
            if isinstance(slave, IsolatedSlave):
                slave.begin_close()
        for slave in self.slaves.values():
            slave.close()
        shutil.rmtree(self._tmp, ignore_errors=True)

    def close(self) -> None:
        """End the run if it is still going (observers see an interruption), close the
        observers, free the FMUs. Safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        try:
            if not self._ended:
                if self._initialized and not self.finished:
                    self._end(SimulationError("run interrupted", time=ns_to_s(self.time_ns)))
                else:
                    self._end(None)
        finally:
            self._free()

    def __enter__(self) -> "Execution":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc is not None and not self._ended:
            try:
                self._end(exc)
            except Exception:  # pragma: no cover
                pass
        self.close()


def _fmu_sha256(path: str) -> str:
    """SHA-256 (hex) of an FMU file, or of an unpacked FMU folder's files."""
    digest = hashlib.sha256()
    p = Path(path)
    files = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
    for f in files:
        if f is not p:
            digest.update(str(f.relative_to(p)).encode() + b"\0")
        digest.update(f.read_bytes())
    return digest.hexdigest()


def _early_actions(events: Scenario, time_ns: int) -> list[str]:
    """What of a branch's scenario would act before the checkpoint's time."""
    out = []
    for ev in events.events:
        if ev.time_ns < time_ns:
            out.append(f"event at t = {ev.time_ns * 1e-9:g} s is before the branch point "
                       f"t = {time_ns * 1e-9:g} s")
    for spec in events.manipulators:
        start = spec.start_ns
        if spec.enabled and (start is None or start < time_ns):
            out.append(f"manipulator {spec.name} acts before the "
                       f"branch point t = {time_ns * 1e-9:g} s (give it start >= "
                       f"{time_ns * 1e-9:g})")
    return out


def _dump_objects(objects: Sequence[Any]) -> bytes:
    """The attributes of ``objects`` pickled together; a reference from one to another
    (timed events to the signal chains they switch) stays a reference to it."""
    ids = {id(obj): i for i, obj in enumerate(objects)}

    class _Pickler(pickle.Pickler):
        def persistent_id(self, obj):
            return ids.get(id(obj))

    buffer = io.BytesIO()
    _Pickler(buffer, protocol=pickle.HIGHEST_PROTOCOL).dump([vars(o) for o in objects])
    return buffer.getvalue()


def _load_objects(objects: Sequence[Any], data: bytes) -> None:
    """Restore :func:`_dump_objects`'s attributes into the same (kind of) objects."""

    class _Unpickler(pickle.Unpickler):
        def persistent_load(self, pid):
            return objects[pid]

    states = _Unpickler(io.BytesIO(data)).load()
    if len(states) != len(objects):
        raise ConfigurationError(f"the checkpoint holds {len(states)} manipulators, this "
                                 f"run has {len(objects)}: resume with the same scenario")
    for obj, state in zip(objects, states):
        vars(obj).update(state)
