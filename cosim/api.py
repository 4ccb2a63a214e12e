"""The plain Python API of the master: :func:`run_system`, :func:`run_scenario`,
:class:`RunResult`.

>>> from walkassist.cosim import run_scenario
>>> r = run_scenario("paper-flat-16", fmu_dir="build/fmus")
>>> r.goal_error_position, r.real_time_factor
"""

from __future__ import annotations

import contextlib
import math
import os
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ..errors import ConfigurationError
from .algorithm import Algorithm
from .execution import Execution
from .manipulator import Manipulator
from .observer import Observer, ns_to_s, s_to_ns
from .recorder import Recorder, Recording
from .slave import describe_fmu
from .system import (Component, Connection, ParameterValue, System, VariableId,
                     read_system)

__all__ = [
    "MODE_NAMES",
    "RunResult",
    "run_system",
    "run_scenario",
    "apply_replacements",
    "parameter_values",
    "HUMAN_INTERFACE_INPUTS",
]

#: Controller ``mode`` codes (docs/architecture.md) -> names used in summaries.
MODE_NAMES = {0: "passive", 1: "passive_free_heading", 2: "active", 3: "fallback", 4: "done"}

#: Inputs a human model may have (docs/human-model-interface.md), fed from the walker.
HUMAN_INTERFACE_INPUTS = ("x", "y", "theta", "v", "omega", "alpha")


@dataclass(frozen=True)
class RunResult:
    """The outcome of a run (see ``docs/architecture.md``).

    Attributes
    ----------
    scenario : str or None
    system_path : str
    stop_reason : str
        ``"stop_time"``, ``"stop_signal"`` or ``"terminated"``.
    end_time : float
        Simulation time at the end [s].
    n_steps : int
    step_size : float
        Communication step [s].
    algorithm : str
    final : Mapping[str, object]
        Every observed variable at the end, by ``"component.variable"``.
    goal_error_position : float or None
        Distance of the walker (x, y) from the controller's goal (goal_x, goal_y) [m].
    goal_error_heading : float or None
        Heading error theta - goal_theta wrapped to [-pi, pi] [rad].
    mode_time : Mapping[str, float]
        Simulated time in each controller mode [s] (:data:`MODE_NAMES`).
    wall_time : float
        [s]
    real_time_factor : float
        Simulated time / wall time.
    warnings : tuple of str
    recording : Recording or None
    """

    scenario: str | None
    system_path: str
    stop_reason: str
    end_time: float
    n_steps: int
    step_size: float
    algorithm: str
    final: Mapping[str, Any]
    goal_error_position: float | None
    goal_error_heading: float | None
    mode_time: Mapping[str, float]
    wall_time: float
    real_time_factor: float
    warnings: tuple[str, ...] = ()
    recording: Recording | None = field(default=None, repr=False)

    @property
    def reached_goal(self) -> bool | None:
        """Within 5 cm and 2 degrees of the goal (``None`` without a goal)."""
        if self.goal_error_position is None or self.goal_error_heading is None:
            return None
        return self.goal_error_position <= 0.05 and abs(self.goal_error_heading) <= math.radians(2)

    def summary(self) -> dict[str, Any]:
        """JSON-ready dict (what ``walkassist run --json`` prints)."""
        return {
            "scenario": self.scenario,
            "system": self.system_path,
            "stop_reason": self.stop_reason,
            "end_time": self.end_time,
            "n_steps": self.n_steps,
            "step_size": self.step_size,
            "algorithm": self.algorithm,
            "goal_error_position": self.goal_error_position,
            "goal_error_heading": self.goal_error_heading,
            "goal_error_heading_deg": None if self.goal_error_heading is None
            else math.degrees(self.goal_error_heading),
            "reached_goal": self.reached_goal,
            "mode_time": dict(self.mode_time),
            "wall_time": self.wall_time,
            "real_time_factor": self.real_time_factor,
            "warnings": list(self.warnings),
        }


class _ModeTimer(Observer):
    """Counts the simulated time in each controller mode (fast path: one slot read)."""

    def __init__(self, execution: Execution, vid: VariableId) -> None:
        self._arr, self._j = execution.algorithm.value_slot(vid)
        self.counts: dict[int, int] = {}

    def step_complete(self, view, step_size_ns, time_ns):
        m = int(self._arr[self._j])
        self.counts[m] = self.counts.get(m, 0) + step_size_ns


def parameter_values(system: System, assignments: Mapping[str, Any] | Sequence[str],
                     *, source: str = "command line") -> tuple[ParameterValue, ...]:
    """Parameter values from ``{"comp.var": value}`` or ``["comp.var=value", ...]``.

    The type is taken from the component's FMU (values stay text until checked).
    """
    if not isinstance(assignments, Mapping):
        items = {}
        for a in assignments:
            name, sep, value = a.partition("=")
            if not sep:
                raise ConfigurationError(f"--param {a!r}: expected component.variable=value")
            items[name.strip()] = value.strip()
        assignments = items
    out = []
    for name, value in assignments.items():
        vid = VariableId.parse(name)
        comp = system.component(vid.component)
        if comp is None:
            raise ConfigurationError(f"no component {vid.component} (parameter {name})",
                                     path=system.path)
        d = describe_fmu(comp.source, component=comp.name)
        v = d.variable(vid.variable)
        if v is None:
            raise ConfigurationError("unknown variable", path=d.path, component=vid.component,
                                     variable=vid.variable)
        out.append(ParameterValue(vid, v.type, value, None, source))
    return tuple(out)


def apply_replacements(system: System, replacements: Mapping[str, str | os.PathLike]
                       ) -> tuple[System, list[str]]:
    """Swap components' FMUs, keeping the connections the new FMU can take.

    Connections into inputs the new FMU lacks are dropped; the new FMU's unconnected
    inputs are connected by name to the one other component with an output of that
    name (a human model's ``x``, ``v``, ... come from the walker,
    ``docs/human-model-interface.md``); parameters it lacks are dropped. Connections
    from outputs it lacks are an error (checked later with the rest of the system).

    Returns
    -------
    (System, list of str)
        The new system and the warnings to report.
    """
    warnings: list[str] = []
    comps = list(system.components)
    connections = list(system.connections)
    parameters = list(system.parameters)
    for name, path in replacements.items():
        idx = next((i for i, c in enumerate(comps) if c.name == name), None)
        if idx is None:
            raise ConfigurationError(f"--replace {name}=...: no component {name} in the system",
                                     path=system.path)
        path = str(Path(path).resolve())
        d = describe_fmu(path, component=name)
        comps[idx] = Component(name, path, (), comps[idx].step_multiple)
        fmu_name = Path(path).name
        inputs = {v.name for v in d.by_causality("input")}
        connections = _drop_unknown(connections, lambda c: c.end, name, inputs, warnings,
                                    lambda c: f"{fmu_name} has no such input; "
                                              f"connection {c} dropped")
        driven = {c.end for c in connections}
        for inp in sorted(inputs):
            vid = VariableId(name, inp)
            if vid in driven:
                continue
            sources = []
            for other in comps:
                if other.name == name:
                    continue
                od = describe_fmu(other.source, component=other.name)
                ov = od.variable(inp)
                if ov is not None and ov.causality == "output":
                    sources.append(VariableId(other.name, inp))
            if len(sources) == 1:
                connections.append(Connection(sources[0], vid))
                warnings.append(f"{vid}: connected by name from {sources[0]}")
        parameters = _drop_unknown(parameters, lambda p: p.target, name,
                                   {v.name for v in d.variables}, warnings,
                                   lambda p: f"{fmu_name} has no such variable; "
                                             "parameter dropped")
    return replace(system, components=tuple(comps), connections=tuple(connections),
                   parameters=tuple(parameters)), warnings


def _drop_unknown(items: list, variable_of, component: str, known: set, warnings: list,
                  why) -> list:
    """``items`` without those whose variable (``variable_of(item)``) belongs to
    ``component`` but is not among ``known``; each dropped one adds a warning
    ``"comp.var: <why(item)>"``."""
    kept = []
    for item in items:
        vid = variable_of(item)
        if vid.component == component and vid.variable not in known:
            warnings.append(f"{vid}: {why(item)}")
            continue
        kept.append(item)
    return kept


def run_system(system: System | str | os.PathLike, *,
               parameters: Mapping[str, Any] | Sequence[str] | None = None,
               replacements: Mapping[str, str | os.PathLike] | None = None,
               stop_time: float | None = None, step_size: float | None = None,
               algorithm: Algorithm | str | None = None,
               observers: Sequence[Observer] = (),
               manipulators: Sequence[Manipulator] = (),
               record: bool = False, scenario: str | None = None,
               progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Run a system to its stop time or stop signal.

    Parameters
    ----------
    system : System or path-like
        A :class:`~walkassist.cosim.system.System` or an ``.ssp``/``.ssd``/folder.
    parameters : mapping or sequence of str, optional
        ``{"human.f_m": 12}`` or ``["human.f_m=12"]``, applied last.
    replacements : mapping, optional
        ``{"human": "other.fmu"}``, see :func:`apply_replacements`.
    stop_time, step_size : float, optional
        [s]; default the system's.
    algorithm : Algorithm or str, optional
        ``"gauss-seidel"`` (default of the paper system) or ``"jacobi"``.
    observers : sequence of Observer
        Extra observers (the MCAP logger); they are closed at the end, also on failure.
    manipulators : sequence of Manipulator
    record : bool
        Keep every observed value in :attr:`RunResult.recording`.
    scenario : str, optional
        Name to report.
    progress : callable(time_ns, stop_time_ns), optional

    Returns
    -------
    RunResult

    Raises
    ------
    ConfigurationError, FMUError
        Bad input, before the first step.
    SimulationError
        A fault during the run (FMICallError, NonFiniteValueError, ...).
    """
    with contextlib.ExitStack() as stack:
        for obs in observers:
            stack.callback(obs.close)
        if not isinstance(system, System):
            system = read_system(system)
        warnings: list[str] = []
        if replacements:
            system, warnings = apply_replacements(system, replacements)
        if parameters:
            system = system.with_parameters(parameter_values(system, parameters))
        recorder = Recorder() if record else None
        obs_list = list(observers) + ([recorder] if recorder else [])
        ex = Execution(system, observers=obs_list, manipulators=manipulators,
                       algorithm=algorithm,
                       step_size_ns=None if step_size is None else s_to_ns(step_size),
                       stop_time_ns=None if stop_time is None else s_to_ns(stop_time),
                       scenario=scenario, extra_warnings=warnings)
        stack.enter_context(ex)
        timer = None
        if system.component("controller") is not None and \
                "mode" in ex.algorithm.observed_names("controller"):
            timer = _ModeTimer(ex, VariableId("controller", "mode"))
            ex.observers.append(timer)
        wall0 = _time.perf_counter()
        reason = ex.run(progress=progress)
        wall = _time.perf_counter() - wall0
        final = {}
        for comp in ex.components:
            for n, v in zip(ex.algorithm.observed_names(comp), ex.values(comp)):
                final[f"{comp}.{n}"] = v
        pos_err = head_err = None
        if all(k in final for k in ("walker.x", "walker.y", "controller.goal_x",
                                    "controller.goal_y")):
            pos_err = math.hypot(final["walker.x"] - final["controller.goal_x"],
                                 final["walker.y"] - final["controller.goal_y"])
        if "walker.theta" in final and "controller.goal_theta" in final:
            d = final["walker.theta"] - final["controller.goal_theta"]
            head_err = math.atan2(math.sin(d), math.cos(d))
        mode_time = {}
        if timer is not None:
            mode_time = {name: ns_to_s(timer.counts.get(m, 0)) for m, name in MODE_NAMES.items()}
            for m, t in sorted(timer.counts.items()):
                if m not in MODE_NAMES:
                    mode_time[f"mode_{m}"] = ns_to_s(t)
        sim = ns_to_s(ex.time_ns - ex.start_time_ns)
        return RunResult(
            scenario=scenario, system_path=system.path, stop_reason=reason,
            end_time=ns_to_s(ex.time_ns), n_steps=ex.n_steps,
            step_size=ns_to_s(ex.step_size_ns), algorithm=ex.algorithm_kind.value,
            final=final, goal_error_position=pos_err, goal_error_heading=head_err,
            mode_time=mode_time, wall_time=wall,
            real_time_factor=sim / wall if wall > 0 else math.inf,
            warnings=tuple(ex.warnings),
            recording=recorder.recording if recorder else None)


def run_scenario(name: str, *, fmu_dir: str | os.PathLike | None = None,
                 parameters: Mapping[str, Any] | Sequence[str] | None = None,
                 replacements: Mapping[str, str | os.PathLike] | None = None,
                 stop_time: float | None = None, step_size: float | None = None,
                 algorithm: Algorithm | str | None = None,
                 observers: Sequence[Observer] = (),
                 manipulators: Sequence[Manipulator] = (),
                 record: bool = False,
                 progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Run a named scenario (:data:`walkassist.cosim.scenario.SCENARIOS`).

    ``fmu_dir`` defaults to ``$WALKASSIST_FMU_DIR``, else ``./build/fmus``. The other
    parameters are those of :func:`run_system`.
    """
    from .scenario import get_scenario, load_scenario
    from .manipulator import ScheduledValues
    with contextlib.ExitStack() as stack:
        for obs in observers:  # closed on bad input too (closing twice is safe)
            stack.callback(obs.close)
        system = load_scenario(name, fmu_dir=fmu_dir)
        events = get_scenario(name).events
        if events:
            manipulators = tuple(manipulators) + (ScheduledValues(
                [(e.time_ns, e.variable, e.value) for e in events]),)
        return run_system(system, parameters=parameters, replacements=replacements,
                          stop_time=stop_time, step_size=step_size, algorithm=algorithm,
                          observers=observers, manipulators=manipulators, record=record,
                          scenario=name, progress=progress)
