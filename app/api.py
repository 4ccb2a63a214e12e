"""The walk-assist application's Python API: run a shipped scenario or any system with
the walk-assist outcome.

>>> from walkassist.app import run_scenario
>>> r = run_scenario("paper-flat-16", fmu_dir="build/fmus")
>>> r.goal_error_position, r.mode_time, r.real_time_factor
"""

from __future__ import annotations

import contextlib
import os
from typing import Any, Callable, Mapping, Sequence

from ..cosim.algorithm import Algorithm
from ..cosim.api import Interfaces, run_system
from ..cosim.isolation.master import Isolation
from ..cosim.manipulator import Manipulator
from ..cosim.observer import Observer
from ..cosim.scenario import Scenario, read_scenario
from ..cosim.ssp.system import System
from .outcome import ModeTimer, WalkAssistResult, walk_assist_result
from .scenarios import load_scenario, scenario_events

__all__ = ["run_walkassist", "run_scenario"]


def run_walkassist(system: System | str | os.PathLike, *,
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
                   loop_solver: str | None = None,
                   checkpoint_every: float | None = None, resume: Any = None,
                   branch: bool = False) -> WalkAssistResult:
    """Run a system through the master and add the walk-assist outcome.

    The keywords are those of :func:`walkassist.cosim.api.run_system`. A system without
    a walker or a controller runs all the same; its goal errors are None and its
    ``mode_time`` is empty.

    Returns
    -------
    WalkAssistResult
    """
    timer = ModeTimer()
    run = run_system(system, parameters=parameters, replacements=replacements,
                     stop_time=stop_time, step_size=step_size, algorithm=algorithm,
                     observers=(*observers, timer), manipulators=manipulators,
                     record=record, scenario=scenario, progress=progress,
                     isolation=isolation, events=events, interfaces=interfaces,
                     loop_solver=loop_solver,
                     checkpoint_every=checkpoint_every, resume=resume, branch=branch)
    return walk_assist_result(run, timer)


def run_scenario(name: str, *, fmu_dir: str | os.PathLike | None = None,
                 parameters: Mapping[str, Any] | Sequence[str] | None = None,
                 replacements: Mapping[str, str | os.PathLike] | None = None,
                 stop_time: float | None = None, step_size: float | None = None,
                 algorithm: Algorithm | str | None = None,
                 observers: Sequence[Observer] = (),
                 manipulators: Sequence[Manipulator] = (),
                 record: bool = False,
                 progress: Callable[[int, int], None] | None = None,
                 isolation: Isolation | None = None,
                 events: Scenario | str | os.PathLike | None = None,
                 interfaces: Interfaces | None = None,
                 loop_solver: str | None = None,
                 checkpoint_every: float | None = None, resume: Any = None,
                 branch: bool = False) -> WalkAssistResult:
    """Run a named scenario (:data:`walkassist.app.scenarios.SCENARIOS`).

    ``fmu_dir`` defaults to ``$WALKASSIST_FMU_DIR``, else ``./build/fmus``, else the
    per-user FMU cache (:func:`~walkassist.app.scenarios.default_fmu_dir`). ``events``
    (manipulators and timed events, or a scenario file) apply after the scenario's own.
    The other keywords are those of :func:`run_walkassist`.
    """
    with contextlib.ExitStack() as stack:
        for obs in observers:  # closed on bad input too (closing twice is safe)
            stack.callback(obs.close)
        system = load_scenario(name, fmu_dir=fmu_dir)
        script = scenario_events(name)
        if events is not None:
            script = script + (events if isinstance(events, Scenario) else read_scenario(events))
        return run_walkassist(system, parameters=parameters, replacements=replacements,
                              stop_time=stop_time, step_size=step_size,
                              algorithm=algorithm, observers=observers,
                              manipulators=manipulators, record=record, scenario=name,
                              progress=progress, isolation=isolation, events=script or None,
                              interfaces=interfaces, loop_solver=loop_solver,
                              checkpoint_every=checkpoint_every, resume=resume,
                              branch=branch)
