"""The plain Python API of the master: :func:`run_system` and its :class:`RunResult`.

>>> from walkassist.cosim import run_system
>>> r = run_system("build/fmus/paper.ssp", stop_time=5.0)
>>> r.stop_reason, r.final["walker.x"], r.real_time_factor

The master knows no application: what a run means for a walk-assist robot (goal
error, time in each controller mode) is computed above it, in :mod:`walkassist.app`.
"""

from __future__ import annotations

import contextlib
import math
import os
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from ..errors import ConfigurationError
from ..recording.format import Checkpoint
from ..recording.reader import CheckpointRef, load_checkpoint
from .algorithm import Algorithm, LoopSolver
from .execution import Execution
from .fmi.description import Implementation, describe_fmu
from .fmi.solvers import SolverSpec
from .isolation.master import Isolation, apply_isolation
from .manipulator import Manipulator
from .observer import Observer, ns_to_s, s_to_ns
from .observer.recorder import Recorder, Recording
from .scenario import Scenario, read_scenario, system_scenario
from .ssp.reader import read_system
from .ssp.system import Connection, ParameterValue, System, VariableId

__all__ = [
    "Interfaces",
    "RunResult",
    "run_system",
    "apply_replacements",
    "parameter_values",
]


@dataclass(frozen=True)
class RunResult:
    """The outcome of a run (see ``docs/architecture.md``).

    Attributes
    ----------
    scenario : str or None
        The name the run was given (a scenario's), or None.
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
    wall_time : float
        [s]
    real_time_factor : float
        Simulated time / wall time.
    warnings : tuple of str
    recording : Recording or None
    loop : Mapping or None
        With an iterated algebraic loop: the loop solver's figures (``solver``,
        ``steps``, ``iterations``, ``evaluations``, ``unconverged_steps``,
        ``max_residual``; :meth:`~.algorithm.FixedStepAlgorithm.loop_report`).
    """

    scenario: str | None
    system_path: str
    stop_reason: str
    end_time: float
    n_steps: int
    step_size: float
    algorithm: str
    final: Mapping[str, Any]
    wall_time: float
    real_time_factor: float
    warnings: tuple[str, ...] = ()
    recording: Recording | None = field(default=None, repr=False)
    loop: Mapping[str, Any] | None = None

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
            "wall_time": self.wall_time,
            "real_time_factor": self.real_time_factor,
            "warnings": list(self.warnings),
            **({"loop": dict(self.loop)} if self.loop is not None else {}),
        }


def _step_size_ns(step_size: float) -> int:
    """A communication step given in seconds, in the master's nanoseconds; a step that
    is not positive, or below the resolution of 1 ns, is a :class:`ConfigurationError`."""
    step = float(step_size)
    if not (math.isfinite(step) and step > 0.0):
        raise ConfigurationError(f"step size {step_size!r} s: it must be positive")
    step_ns = s_to_ns(step)
    if step_ns < 1:
        raise ConfigurationError(f"step size {step_size!r} s: below the master's time "
                                 "resolution, 1 ns")
    return step_ns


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
    name (e.g. a replacement plant model's ``u`` from the one ``u`` output); parameters it
    lacks are dropped. Connections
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
        comps[idx] = replace(comps[idx], source=path, connectors=())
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


@dataclass(frozen=True)
class Interfaces:
    """Which FMI interface components run through, and how the master integrates those
    it runs as Model Exchange FMUs; over the system's own (SSP ``implementation``,
    ``<wa:Solver/>``).

    Attributes
    ----------
    implementation : tuple of (component, Implementation)
    solver : tuple of (component, SolverSpec)
    """

    implementation: tuple[tuple[str, Implementation], ...] = ()
    solver: tuple[tuple[str, SolverSpec], ...] = ()

    @classmethod
    def from_options(cls, *, implementation: Iterable[str] = (),
                     solver: Iterable[str] = ()) -> "Interfaces":
        """From ``--implementation COMP=me|cs|any`` and ``--solver COMP=cvode:rtol=1e-6``
        style items.

        Raises
        ------
        ConfigurationError
            Naming the option and the item.
        """
        impl, solvers = [], []
        for option, items, out in (("--implementation", implementation, impl),
                                   ("--solver", solver, solvers)):
            for item in items:
                comp, sep, text = str(item).partition("=")
                if not sep or not comp.strip():
                    raise ConfigurationError(f"{option} {item!r}: expected COMPONENT=VALUE")
                where = f"{option} {item}: "
                if option == "--solver":
                    out.append((comp.strip(), SolverSpec.parse(text, where=where)))
                    continue
                try:
                    out.append((comp.strip(), Implementation.parse(text)))
                except ValueError as err:
                    raise ConfigurationError(f"{where}{err}") from None
        return cls(tuple(impl), tuple(solvers))

    def apply(self, system: System) -> System:
        """``system`` with these settings on its components.

        Raises
        ------
        ConfigurationError
            A component the system does not have.
        """
        comps = {c.name: c for c in system.components}
        for option, items, key in (("--implementation", self.implementation, "implementation"),
                                   ("--solver", self.solver, "solver")):
            for name, value in items:
                if name not in comps:
                    raise ConfigurationError(f"{option} {name}=...: no component {name} in "
                                             "the system", path=system.path)
                comps[name] = replace(comps[name], **{key: value})
        return replace(system, components=tuple(comps[c.name] for c in system.components))


def run_system(system: System | str | os.PathLike, *,
               parameters: Mapping[str, Any] | Sequence[str] | None = None,
               replacements: Mapping[str, str | os.PathLike] | None = None,
               stop_time: float | None = None, step_size: float | None = None,
               algorithm: Algorithm | str | None = None,
               observers: Sequence[Observer] = (),
               manipulators: Sequence[Manipulator] = (),
               record: bool = False, scenario: str | None = None,
               progress: Callable[[int, int], None] | None = None,
               isolation: Isolation | None = None,
               events: Scenario | str | os.PathLike | None = None,
               interfaces: Interfaces | None = None,
               loop_solver: LoopSolver | str | None = None,
               checkpoint_every: float | None = None,
               resume: Checkpoint | CheckpointRef | str | None = None,
               branch: bool = False) -> RunResult:
    """Run a system to its stop time or stop signal.

    Parameters
    ----------
    system : System or path-like
        A :class:`~walkassist.cosim.ssp.system.System` or an ``.ssp``/``.ssd``/folder.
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
    isolation : Isolation, optional
        Which components run in worker processes (see
        :func:`~walkassist.cosim.isolation.master.apply_isolation`); by default those the
        system's annotations say and the replaced ones.
    events : Scenario or path-like, optional
        Signal manipulators and timed events (:mod:`.scenario`), or a TOML scenario
        file; applied after those the system carries (its SSP annotation).
    interfaces : Interfaces, optional
        Components' FMI interfaces (Model Exchange or co-simulation) and Model
        Exchange solvers, over the system's.
    loop_solver : LoopSolver or str, optional
        How algebraic loops are solved: ``"fixed-point"`` (default) or ``"newton"``.
    checkpoint_every : float, optional
        Take a checkpoint every this many seconds of simulation time (the MCAP logger
        stores them in the recording). Default none.
    resume : Checkpoint or str, optional
        Continue from a checkpoint (or ``"RUN.mcap"`` / ``"RUN.mcap@T"``: the last one
        of that recording, or the one at T [s]); the run's recording starts with the
        messages of the run it was taken in up to then.
    branch : bool, default False
        With ``resume``: start this run's own events, manipulators and tunable
        parameters from the checkpoint instead of continuing the checkpoint's
        (see :class:`~walkassist.cosim.execution.Execution`).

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
        system = apply_isolation(system, isolation, foreign=replacements or ())
        if interfaces is not None:
            system = interfaces.apply(system)
        if parameters:
            system = system.with_parameters(parameter_values(system, parameters))
        script = Scenario()
        if system.scenario_text:
            script = script + system_scenario(system)
        if events is not None:
            script = script + (events if isinstance(events, Scenario) else read_scenario(events))
        recorder = Recorder() if record else None
        obs_list = list(observers) + ([recorder] if recorder else [])
        ex = Execution(system, observers=obs_list, manipulators=manipulators,
                       algorithm=algorithm,
                       step_size_ns=None if step_size is None else _step_size_ns(step_size),
                       stop_time_ns=None if stop_time is None else s_to_ns(stop_time),
                       scenario=scenario, extra_warnings=warnings, events=script or None,
                       loop_solver=loop_solver or LoopSolver.FIXED_POINT,
                       checkpoint_every_ns=(None if checkpoint_every is None
                                            else s_to_ns(checkpoint_every)),
                       resume=(load_checkpoint(resume) if isinstance(resume, (str, CheckpointRef))
                               else resume), branch=branch)
        stack.enter_context(ex)
        wall0 = _time.perf_counter()
        reason = ex.run(progress=progress)
        wall = _time.perf_counter() - wall0
        final = {}
        for comp in ex.components:
            for n, v in zip(ex.algorithm.observed_names(comp), ex.values(comp)):
                final[f"{comp}.{n}"] = v
        sim = ns_to_s(ex.time_ns - ex.start_time_ns)
        loop = ex.algorithm.loop_report()
        if loop and loop["unconverged_steps"]:
            ex.warnings.append(
                f"algebraic loop ({loop['solver']}): {loop['unconverged_steps']} of "
                f"{loop['steps']} steps did not converge within "
                f"{ex.algorithm.max_iterations} iterations (largest residual "
                f"{loop['max_residual']:.3g})")
        return RunResult(
            scenario=scenario, system_path=system.path, stop_reason=reason,
            end_time=ns_to_s(ex.time_ns), n_steps=ex.n_steps,
            step_size=ns_to_s(ex.step_size_ns), algorithm=ex.algorithm_kind.value,
            final=final, wall_time=wall,
            real_time_factor=sim / wall if wall > 0 else math.inf,
            warnings=tuple(ex.warnings),
            recording=recorder.recording if recorder else None, loop=loop)
