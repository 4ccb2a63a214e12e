"""The model-predictive supervisor of paper section V.

Every re-planning period the supervisor reads the measured state, the user force (held
constant over the prediction) and the slope angle, fits the cubic slope of eq. 28-29
between here and the goal, and re-plans to the goal with the cascade

    passive  ->  passive with free final heading  ->  active

taking the first mode that yields a plan feasible on the verification grid. Between
re-plans it outputs the gains of the current plan at the current time.

Lifecycle: construct with validated :class:`ControllerSettings` (bad parameters raise
:class:`~walkassist.errors.ParameterError` there), then call :meth:`MPCController.step`
once per communication step with increasing times.

Policies:

- *end-game*: once the current plan has less than ``endgame_time`` left, re-planning
  stops and the plan is followed to its end (re-planning that close to the goal is
  ill-posed: the accelerations needed grow like error / tf^2);
- *stop*: the mode becomes done when the walker crosses the goal line (the line through
  the goal, normal to the goal heading) near the goal, or when the followed plan ends;
- *warm start*: every solve starts from the previous plan shifted in time; a mode that
  failed while a later one succeeded is skipped for ``retry_period`` and then tried
  again first (the cascade's order is kept) with a budget of ``retry_iterations`` SLSQP
  iterations and no grid refinement; each retry that fails again doubles the wait, up
  to four ``retry_period``; when every mode waits, all are tried again;
- *fallback*: when the measurement is not finite, every mode fails, or the re-plan ran
  out of its time budget without a plan to keep, the mode is fallback, the reason is
  logged as an event, and the gains are the safe braking law of
  :func:`~walkassist.models.controller.safety.fallback_gains` (K > 0: brake to a safe
  speed at a comfortable deceleration, keep the heading);
- *budget*: a re-planning cascade may do ``evaluation_budget`` evaluations (and take
  ``time_budget`` of CPU time, when set); when it runs out the current plan is kept
  (logged, ``overrun_count``), or without one the fallback brakes; the next cascade
  continues the solve that ran out exactly where it stopped (at most ``max_resumes``
  times, then its mode counts as failed), and its plan starts at the time of the
  measurement it was solved from;
- *real-time iterations*: a warm re-plan from a settled plan does ``replan_iterations``
  SLSQP iterations, and its first iterate that passes the verification is the plan;
- *speed limit*: the plans keep v <= ``safety.v_max`` and, in every mode, the speed
  guard (:func:`~walkassist.models.controller.safety.guard_gains`) adds braking near the
  limit.

Gains are always finite and within [-K_max, K_max]; outside the active mode they are
>= 0.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, replace
from enum import IntEnum

import numpy as np

from ...errors import ParameterError, PlanningError, PlanningTimeout
from .._checks import value_problems
from ..slope import fit_cubic_slope
from ..walker.dynamics import WalkerParameters, derivatives
from .planner import Budget, BoundaryState, Plan, PlanMode, PlannerSettings, Solve
from .safety import SafetySettings, fallback_gains, guard_gains

__all__ = [
    "ControllerMode",
    "Goal",
    "ControllerSettings",
    "Measurement",
    "ControlOutput",
    "ControllerEvent",
    "MPCController",
    "N_PREVIEW",
]

#: Number of plan points in the controller's preview outputs (equally spaced in plan
#: time from the plan's start, the re-plan instant, to its end).
N_PREVIEW = 10


class ControllerMode(IntEnum):
    """The controller's ``mode`` output (docs/architecture.md)."""

    PASSIVE = 0
    PASSIVE_FREE_HEADING = 1
    ACTIVE = 2
    FALLBACK = 3
    DONE = 4


@dataclass(frozen=True)
class Goal:
    """The goal state.

    Parameters
    ----------
    x, y : float
        Position [m].
    theta : float
        Heading [rad].
    v : float
        Speed [m/s], > 0 (the walker passes the goal walking).
    z : float
        Ground height at the goal [m].
    alpha : float
        Slope angle at the goal [rad].
    """

    x: float = 6.0
    y: float = 6.0
    theta: float = math.pi / 2
    v: float = 1.0
    z: float = 0.0
    alpha: float = 0.0


@dataclass(frozen=True)
class ControllerSettings:
    """Parameters of the controller.

    Parameters
    ----------
    goal : Goal
    period : float
        Re-planning period [s], > 0; default 0.1.
    params : WalkerParameters
        The controller's copy of the walker parameters; ``params.tau_max`` [N m] is the
        torque limit of the plans.
    planner : PlannerSettings
    compute_latency : float
        Delay [s] before a new plan is applied, >= 0; default 0. No new re-plan starts
        while a plan is pending, so the effective period is at least the latency.
    endgame_time : float
        Remaining plan time [s] below which re-planning stops; default 0.6.
    capture_radius : float
        Largest distance from the goal [m] at which crossing the goal line stops;
        default 1.
    retry_iterations : int
        SLSQP iteration budget of a mode that failed at the previous re-plan (tried
        again first, as the cascade demands, but cheaply: also at most three times as
        many evaluations); default 4.
    retry_period : float
        A mode that failed while a later one succeeded is tried again (cheaply) only
        this long [s] after its failure; until then the cascade skips it; default 0.5.
        Each retry that fails again doubles the wait, up to 4 ``retry_period``.
    free_heading_min_time : float
        The mode with a free final heading is tried only while the plan in use has more
        than this left [s]; closer to the goal the cascade is passive -> active, so the
        goal heading is reached (with active steering if need be); default 2.
    safety : SafetySettings
        Speed limit (also the plans' ``v_max``), the fallback's safe speed and
        deceleration.
    horizon : float
        Length [m] of the receding horizon, >= 0 (0: always plan to the goal); default
        12. Farther than 1.5 horizons from the goal a plan ends one horizon ahead on the
        line to the goal, heading along it at the goal speed, so the cost of a re-plan
        and the plan's quality do not depend on the distance to the goal.
    evaluation_budget : int
        Evaluations of the nonlinear programs (each a batched evaluation of the flat
        map with the optimiser's step, 0.2-0.4 ms here; on a grid k times as fine it
        counts k^2) the whole re-planning cascade may do, >= 0 (0: unlimited); default
        40 (the cold first plans of the paper's cases fit). The deterministic bound of
        the re-planning latency: a run gives the same plans on any machine.
    time_budget : float
        CPU time [s] of the controller's thread a re-planning cascade may take, >= 0;
        default 0 (unlimited). For real-time use: CPU rather than wall time, so that a
        busy host does not count against the controller (on a dedicated on-board
        computer the two agree), but a run that meets it is no longer reproducible.
    max_resumes : int
        A solve that ran out of budget is continued by the next re-plan exactly where
        it stopped (the same problem, SLSQP's state kept), at most this many times in a
        row; then its mode counts as failed (skipped for ``retry_period``); default 3.
    replan_iterations : int
        SLSQP iterations a warm-started solve may do per re-plan, >= 0 (0: no limit
        but ``planner.max_iter``); default 2. A real-time iteration: when they are
        done, the iterate is the new plan if it passes the verification, else the
        current plan is kept and the next re-plan continues the solve. Cold starts and
        continued cold solves are bounded by ``evaluation_budget`` only.
    """

    goal: Goal = Goal()
    period: float = 0.1
    params: WalkerParameters = WalkerParameters()
    planner: PlannerSettings = PlannerSettings()
    compute_latency: float = 0.0
    endgame_time: float = 0.6
    capture_radius: float = 1.0
    retry_iterations: int = 4
    retry_period: float = 0.5
    free_heading_min_time: float = 2.0
    safety: SafetySettings = SafetySettings()
    horizon: float = 12.0
    evaluation_budget: int = 40
    time_budget: float = 0.0
    max_resumes: int = 3
    replan_iterations: int = 1

    def validate(self) -> "ControllerSettings":
        """Raise :class:`~walkassist.errors.ParameterError` naming every bad value."""
        g = self.goal
        problems = value_problems([(f"goal_{n}", getattr(g, n), "finite")
                                   for n in ("x", "y", "theta", "z", "alpha")])
        if not (math.isfinite(g.v) and g.v > 0.0):
            problems.append(f"goal_v = {g.v!r} must be finite and > 0 "
                            "(the plans pass the goal walking)")
        if not (abs(g.alpha) < math.pi / 2):
            problems.append(f"goal_alpha = {g.alpha!r} must be within (-pi/2, pi/2)")
        problems += value_problems([
            ("period", self.period, "positive"),
            ("compute_latency", self.compute_latency, "nonnegative"),
            ("endgame_time", self.endgame_time, "nonnegative"),
            ("capture_radius", self.capture_radius, "positive")])
        if not (isinstance(self.evaluation_budget, int) and self.evaluation_budget >= 0):
            problems.append(f"evaluation_budget = {self.evaluation_budget!r} must be an "
                            "integer >= 0")
        if not (isinstance(self.replan_iterations, int) and self.replan_iterations >= 0):
            problems.append(f"replan_iterations = {self.replan_iterations!r} must be an "
                            "integer >= 0")
        if not (isinstance(self.max_resumes, int) and self.max_resumes >= 0):
            problems.append(f"max_resumes = {self.max_resumes!r} must be an integer >= 0")
        if not (isinstance(self.retry_iterations, int) and self.retry_iterations >= 1):
            problems.append(f"retry_iterations = {self.retry_iterations!r} must be an integer >= 1")
        problems += value_problems([
            ("retry_period", self.retry_period, "nonnegative"),
            ("free_heading_min_time", self.free_heading_min_time, "nonnegative"),
            ("tau_max", self.params.tau_max, "positive"),
            ("time_budget", self.time_budget, "nonnegative"),
            ("horizon", self.horizon, "nonnegative")])
        problems += self.safety.problems()
        if g.v > self.safety.v_max:
            problems.append(f"goal_v = {g.v!r} must not exceed the speed limit "
                            f"v_max = {self.safety.v_max!r}")
        for check in (self.params.validate, self.planner.validate):
            try:
                check()
            except ParameterError as err:
                problems.extend(err.problems or (err.message,))
        if problems:
            raise ParameterError("bad controller parameters", component="controller",
                                 problems=problems, variable=problems[0].split(" ")[0])
        return self


@dataclass(frozen=True)
class Measurement:
    """What the controller reads at a communication point.

    Parameters
    ----------
    x, y : float
        Position [m].
    theta : float
        Heading [rad].
    v : float
        Speed [m/s].
    omega : float
        Turning rate [rad/s].
    alpha : float
        Slope angle [rad].
    z : float
        Height [m].
    F : float
        User force [N].
    """

    x: float
    y: float
    theta: float
    v: float
    omega: float
    alpha: float
    z: float
    F: float

    def non_finite(self) -> list:
        """Names of the fields that are NaN or infinite."""
        return [k for k, v in self.__dict__.items() if not math.isfinite(v)]


@dataclass(frozen=True)
class ControlOutput:
    """The controller's outputs after one step (FMI names, docs/architecture.md).

    Attributes
    ----------
    K_r, K_l : float
        Gains [N m s/rad], finite, |K| <= K_max.
    mode : ControllerMode
    done : bool
    plan_tf, plan_cost : float
        Duration [s] and objective of the plan in use (0 without one).
    solve_time : float
        Wall time of the last re-planning cascade [s].
    solve_iterations : int
        SLSQP iterations of the solve that gave the last plan (0 when it failed).
    feasibility_margin : float
        Verification margin of the plan in use [-] (>= 0).
    replan_count, fallback_count : int
    overrun_count : int
        Re-planning cascades that ran out of their time budget.
    preview_x, preview_y, preview_theta : tuple of float, length N_PREVIEW
        Points of the plan in use [m, m, rad], equally spaced in plan time from its
        start (the re-plan instant, where the walker was predicted to be) to its end, so
        they change only at re-plans; the measured pose repeated when there is no plan.
    """

    K_r: float
    K_l: float
    mode: ControllerMode
    done: bool
    plan_tf: float
    plan_cost: float
    solve_time: float
    solve_iterations: int
    feasibility_margin: float
    replan_count: int
    fallback_count: int
    overrun_count: int
    preview_x: tuple
    preview_y: tuple
    preview_theta: tuple


@dataclass(frozen=True)
class ControllerEvent:
    """Something worth a log line: fallback, mode change, stop.

    Attributes
    ----------
    time : float
        Simulation time [s].
    level : str
        ``"info"`` or ``"warning"``.
    message : str
    """

    time: float
    level: str
    message: str


class MPCController:
    """The re-planning supervisor.

    Parameters
    ----------
    settings : ControllerSettings
        Validated on construction.

    Attributes
    ----------
    events : list of ControllerEvent
        Events since the last :meth:`pop_events`.
    replan_times : list of float
        Wall time of every re-planning cascade [s].
    replan_cpu_times : list of float
        CPU time of this process during every re-planning cascade [s] (less sensitive
        to other processes on a busy machine than the wall time).
    replan_evaluations : list of float
        Evaluations every re-planning cascade did, weighted as its budget counts them
        [-] (<= ``evaluation_budget``; the deterministic measure of its work).
    mode_time : dict
        Simulated time spent in each :class:`ControllerMode` [s]: the interval between
        two outputs counts for the mode of the earlier one.
    """

    def __init__(self, settings: ControllerSettings) -> None:
        self.settings = settings.validate()
        self.events: list = []
        self.replan_times: list = []
        self.replan_cpu_times: list = []
        self.replan_evaluations: list = []
        #: Every plan a re-plan adopted, in order, when set to a list (default None:
        #: not kept); ``bench/planner.py`` solves their programmes again.
        self.plan_log: list | None = None
        self.mode_time = {m: 0.0 for m in ControllerMode}
        self._plan: Plan | None = None
        self._plan_t0 = 0.0
        #: (plan, preview_x, preview_y, preview_theta) of the last plan previewed
        self._preview: tuple | None = None
        self._pending: tuple | None = None  # (apply_time, plan, t0)
        self._next_replan = -math.inf
        self._mode = ControllerMode.FALLBACK
        self._done = False
        self._fallback_reason: str | None = None
        self._fallback_kind: str | None = None
        self._last_time: float | None = None
        self._last_mode = ControllerMode.FALLBACK
        self._last_along: float | None = None
        self._replan_count = 0
        self._fallback_count = 0
        self._solve_time = 0.0
        self._solve_iterations = 0
        self._last_meas: Measurement | None = None
        #: mode -> (time of its last failed attempt [s], wait before the next one [s])
        self._failed_modes: dict = {}
        self._partial: dict = {}  # mode -> last iterate of a solve that ran out of budget
        self._resumes: dict = {}  # mode -> solves in a row that ran out of budget
        self._overrun_count = 0
        self._guarding = False
        self._planner = replace(settings.planner, v_max=settings.safety.v_max)
        self._retry_settings = replace(
            self._planner, max_iter=min(settings.retry_iterations, settings.planner.max_iter),
            max_evaluations=3 * settings.retry_iterations)

    # -- public ---------------------------------------------------------------------
    def pop_events(self) -> list:
        """Return and forget the events logged so far."""
        out, self.events = self.events, []
        return out

    @property
    def plan(self) -> Plan | None:
        """The plan in use (None before the first plan or after a failure)."""
        return self._plan

    def step(self, t: float, meas: Measurement, *, output_time: float | None = None,
             stop_time: float | None = None) -> ControlOutput:
        """Read a measurement at time ``t`` [s], re-plan if due, return the outputs.

        Parameters
        ----------
        t : float
            Time of the measurement [s].
        meas : Measurement
        output_time : float, optional
            Time [s] at which the returned gains are evaluated (default ``t``); an FMU
            passes the middle of the step over which the master holds them.
        stop_time : float, optional
            Time [s] at which a ``done`` returned now takes effect (default
            ``output_time``); the goal-line crossing is predicted to then, and done is
            raised at the stop time nearest to it. An FMU passes the end of its step.

        Returns
        -------
        ControlOutput
        """
        t_out = t if output_time is None else output_time
        if self._done:
            return self._output(t_out, meas)
        bad = meas.non_finite()
        if bad:
            self._enter_fallback(t, f"non-finite measurement {', '.join(bad)}")
            return self._output(t_out, meas)
        self._last_meas = meas
        if self._pending is not None and t >= self._pending[0] - 1e-9:
            _, self._plan, self._plan_t0 = self._pending
            self._mode = ControllerMode(int(self._plan.mode))
            self._pending = None
        t_stop = t_out if stop_time is None else stop_time
        if self._stop_reached(t, meas, max(t_stop - t, 0.0)):
            return self._output(t_out, meas)
        in_endgame = (self._plan is not None and self._fallback_reason is None
                      and self._plan.tf - (t - self._plan_t0) < self.settings.endgame_time)
        # one on-board computer: no new solve while the last result is still pending
        if t >= self._next_replan - 1e-9 and not in_endgame and self._pending is None:
            self._next_replan = t + self.settings.period
            self._replan(t, meas)
        if (self._plan is not None and self._fallback_reason is None
                and t_out - self._plan_t0 >= self._plan.tf):
            self._finish(t, "plan finished")
        return self._output(t_out, meas)

    # -- policies -------------------------------------------------------------------
    def _stop_reached(self, t: float, meas: Measurement, lead: float) -> bool:
        """Goal line crossed, as seen at the output time ``t + lead``.

        With ``lead`` > 0 (an FMU's outputs take effect a step later) the crossing is
        predicted, and done is raised at the output time nearest to it.
        """
        g = self.settings.goal
        dx, dy = meas.x - g.x, meas.y - g.y
        along = dx * math.cos(g.theta) + dy * math.sin(g.theta)
        rate = meas.v * math.cos(meas.theta - g.theta)
        ahead = along + rate * lead
        crossed = (self._last_along is not None and self._last_along < 0.0
                   and ahead >= -0.5 * max(rate, 0.0) * lead
                   and math.hypot(dx, dy) <= self.settings.capture_radius)
        self._last_along = along
        if crossed:
            self._finish(t, "goal line crossed")
        return crossed

    def _finish(self, t: float, why: str) -> None:
        self._done = True
        self._mode = ControllerMode.DONE
        self.events.append(ControllerEvent(t, "info", f"done: {why}"))

    def _enter_fallback(self, t: float, reason: str, detail: str = "", *,
                        kind: str | None = None) -> None:
        """Fallback for ``reason``; logged (with ``detail``) when its ``kind`` (default:
        the reason) differs from the fallback in force."""
        self._fallback_count += 1
        kind = reason if kind is None else kind
        if kind != self._fallback_kind:
            text = f"fallback: {reason}" + (f": {detail}" if detail else "")
            self.events.append(ControllerEvent(t, "warning", text))
        self._fallback_reason = reason
        self._fallback_kind = kind
        self._mode = ControllerMode.FALLBACK

    def _replan(self, t: float, meas: Measurement) -> None:
        s = self.settings
        g = s.goal
        # the CPU clock first: a CPU-clock call can take milliseconds here (measured up
        # to 17 ms on a loaded machine), which the wall time must not include
        t_cpu = _time.process_time()
        t_wall = _time.perf_counter()
        budget = Budget(evaluations=s.evaluation_budget, cpu_time=s.time_budget)
        slope = fit_cubic_slope(meas.y, meas.z, meas.alpha, g.y, g.z, g.alpha)
        delay = s.compute_latency if (self._plan is not None and
                                      self._fallback_reason is None) else 0.0
        t0 = t + delay
        if delay > 0.0:
            # the plan will start when it is ready: from the state predicted for then
            start = BoundaryState(*self._predict(t, meas, delay, slope))
        else:
            start = BoundaryState(meas.x, meas.y, meas.theta, meas.v, meas.omega)
        goal = self._target(start)
        warm = None
        if self._plan is not None and t0 - self._plan_t0 < self._plan.tf:
            warm = (self._plan, t0 - self._plan_t0)  # what is left of it
        reasons = []
        iterations = 0
        new_plan = None
        failed = {}
        out_of_time = False
        modes = list(PlanMode)
        if self._plan is not None and self._plan.tf - (t0 - self._plan_t0) < s.free_heading_min_time:
            # close to the goal the heading must be reached: passive, else active
            modes.remove(PlanMode.PASSIVE_FREE_HEADING)
        # solves that ran out of budget in the previous cascade (only that one: a solve
        # is continued while it is fresh, never picked up again later)
        partial, self._partial = self._partial, {}
        plan_t0 = t0
        waits = self._failed_modes
        if all(m in waits and t - waits[m][0] < waits[m][1] - 1e-9 for m in modes):
            # every mode waits for its retry: a cascade that tried nothing would fall
            # back with a usable plan at hand; try them all again instead
            self._failed_modes = {}
        for mode in modes:
            last_failure, wait = self._failed_modes.get(mode, (None, s.retry_period))
            if last_failure is not None and t - last_failure < wait - 1e-9:
                failed[mode] = (last_failure, wait)
                reasons.append(f"{mode.name.lower()}: not retried before "
                               f"t = {last_failure + wait:.3g} s")
                continue
            cheap = last_failure is not None
            # a retry that fails again waits twice as long, up to 4 retry periods
            again = (t, min(2.0 * wait, 4.0 * s.retry_period) if cheap else s.retry_period)
            settings = self._retry_settings if cheap else self._planner
            solve_t0 = t0
            try:
                if mode in partial:
                    # continue it exactly: the same problem (the start it was given at
                    # solve_t0), SLSQP's state kept
                    solve, solve_t0 = partial[mode]
                else:
                    solve = Solve(start, goal, F=meas.F, slope=slope, params=s.params,
                                  mode=mode, settings=settings, warm_start=warm,
                                  refine=not cheap)
                # a real-time iteration: a warm start gets a few SLSQP iterations per
                # re-plan; a feasible iterate is a plan, the next re-plan goes on from it
                # (once the plan it starts from is settled: after a cold start the
                # solve runs on, within the budget, until SLSQP converges)
                limit = (s.replan_iterations if solve.parent_settled and not cheap
                         and s.replan_iterations > 0 else None)
                new_plan = solve.advance(budget=budget, iterations=limit)
                iterations += new_plan.iterations
                self._resumes.pop(mode, None)
                plan_t0 = solve_t0
                break
            except PlanningTimeout as err:
                # the next cascade continues this solve, at most max_resumes times in a
                # row; then the mode counts as failed
                resumes = self._resumes.get(mode, 0) + 1
                if resumes > s.max_resumes:
                    failed[mode] = again
                    self._resumes.pop(mode, None)
                else:
                    self._partial[mode] = (err.solve, solve_t0)
                    self._resumes[mode] = resumes
                reasons.append(str(err))
                out_of_time = True
                break  # the budget is spent: the later modes were not tried
            except PlanningError as err:
                failed[mode] = again
                self._resumes.pop(mode, None)
                reasons.append(str(err))
        # retries (later, cheap) only for modes that failed while a later one succeeded
        # or ran out of budget; when every mode failed all get the full budget next time
        self._failed_modes = failed if (new_plan is not None or out_of_time) else {}
        self._solve_time = _time.perf_counter() - t_wall
        self.replan_times.append(self._solve_time)
        self.replan_cpu_times.append(_time.process_time() - t_cpu)
        self.replan_evaluations.append(budget.used)
        self._solve_iterations = iterations
        self._replan_count += 1
        if out_of_time:
            self._overrun_count += 1
        if new_plan is None and out_of_time and self._plan_usable(t):
            self.events.append(ControllerEvent(
                t, "warning", "re-plan out of budget, kept the current plan: "
                + "; ".join(reasons)))
            return
        if new_plan is None:
            why = ("re-plan out of budget, no plan to keep" if out_of_time
                   else "no feasible plan in any mode")
            self._enter_fallback(t, why, "; ".join(reasons), kind="no plan")
            return
        if self._fallback_reason is not None:
            self.events.append(ControllerEvent(t, "info", f"recovered from fallback "
                                               f"({self._fallback_reason})"))
            self._fallback_reason = self._fallback_kind = None
        if self._plan is not None and new_plan.mode != self._plan.mode:
            self.events.append(ControllerEvent(
                t, "info", f"mode {ControllerMode(int(new_plan.mode)).name.lower()}"))
        if self.plan_log is not None:
            self.plan_log.append(new_plan)
        if plan_t0 > t:
            self._pending = (plan_t0, new_plan, plan_t0)
        else:  # a continued solve's plan starts where its measurement was taken
            self._plan, self._plan_t0 = new_plan, plan_t0
            self._mode = ControllerMode(int(new_plan.mode))

    def _target(self, start: BoundaryState) -> BoundaryState:
        """What a plan from ``start`` aims at: the goal, or, farther than 1.5 horizons
        from it, the receding horizon's target: one horizon from ``start`` towards the
        goal, heading along that line, at the goal speed."""
        g = self.settings.goal
        h = self.settings.horizon
        dx, dy = g.x - start.x, g.y - start.y
        d = math.hypot(dx, dy)
        if h <= 0.0 or d <= 1.5 * h:
            return BoundaryState(g.x, g.y, g.theta, g.v, 0.0)
        return BoundaryState(start.x + h * dx / d, start.y + h * dy / d, math.atan2(dy, dx),
                             g.v, 0.0)

    def _plan_usable(self, t: float) -> bool:
        """A plan is in use (not in fallback) and has time left at ``t``."""
        return (self._plan is not None and self._fallback_reason is None
                and t - self._plan_t0 < self._plan.tf)

    def _fill(self, meas: Measurement) -> Measurement:
        """``meas`` with its non-finite fields taken from the last finite measurement
        (left non-finite without one: the braking laws then brake hard)."""
        last = self._last_meas
        if last is None:
            return meas
        return Measurement(**{k: (v if math.isfinite(v) else getattr(last, k))
                              for k, v in meas.__dict__.items()})

    def _predict(self, t: float, meas: Measurement, delay: float, slope) -> tuple:
        """State (x, y, theta, v, omega) expected ``delay`` [s] after ``t``.

        The controller's walker model (RK4, steps <= 10 ms) from the measurement, with
        the gains of the plan in use and the measured force held.
        """
        s = self.settings
        n = max(1, math.ceil(delay / 0.01 - 1e-9))
        h = delay / n
        K_r, K_l = self._plan.gains(t - self._plan_t0 + np.arange(2 * n + 1) * (0.5 * h))
        x = (meas.x, meas.y, meas.theta, meas.v, meas.omega, 0.0, 0.0)
        f = lambda st, j: derivatives(st, meas.F, float(K_r[j]), float(K_l[j]), s.params, slope)
        for i in range(n):
            k1 = f(x, 2 * i)
            k2 = f(tuple(a + 0.5 * h * b for a, b in zip(x, k1)), 2 * i + 1)
            k3 = f(tuple(a + 0.5 * h * b for a, b in zip(x, k2)), 2 * i + 1)
            k4 = f(tuple(a + h * b for a, b in zip(x, k3)), 2 * i + 2)
            x = tuple(a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                      for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4))
        return x[:5]

    # -- outputs --------------------------------------------------------------------
    def _gains(self, t_out: float, meas: Measurement) -> tuple:
        """The mode's gains with the speed guard on top; ``meas`` as filled by
        :meth:`_fill`."""
        s = self.settings
        K_max = s.planner.K_max
        K_r, K_l = self._mode_gains(t_out, meas)
        out = guard_gains(K_r, K_l, meas.v, meas.omega, meas.theta, meas.alpha, meas.F,
                          settings=s.safety, params=s.params, K_max=K_max)
        if out != (K_r, K_l) and not self._guarding:
            self.events.append(ControllerEvent(
                t_out, "warning", f"speed guard: v = {meas.v:.3g} m/s near the limit "
                f"{s.safety.v_max:.3g} m/s, braking"))
            self._guarding = True
        elif self._guarding and meas.v < s.safety.v_max - 2.0 * s.safety.band:
            self._guarding = False  # logged again only after a clear release
        return out

    def _mode_gains(self, t_out: float, meas: Measurement) -> tuple:
        s = self.settings
        K_max = s.planner.K_max
        if self._done:
            m = self._last_meas
            if m is None:
                return self._fallback_gains(meas)
            K = m.F * s.params.r ** 2 / (2.0 * max(m.v, 0.1))
            K = min(max(K, 0.0), K_max) if math.isfinite(K) else 0.0
            return K, K
        if self._plan is None or self._fallback_reason is not None:
            return self._fallback_gains(meas)
        tp = t_out - self._plan_t0
        if tp > self._plan.tf:
            return self._fallback_gains(meas)
        K_r, K_l = self._plan.gains_at(tp)
        if not (math.isfinite(K_r) and math.isfinite(K_l)):
            return self._fallback_gains(meas)
        return min(max(K_r, -K_max), K_max), min(max(K_l, -K_max), K_max)

    def _fallback_gains(self, meas: Measurement) -> tuple:
        s = self.settings
        return fallback_gains(meas.v, meas.omega, meas.theta, meas.alpha, meas.F,
                              settings=s.safety, params=s.params, K_max=s.planner.K_max)

    def _output(self, t_out: float, meas: Measurement) -> ControlOutput:
        if self._last_time is not None and t_out > self._last_time:
            self.mode_time[self._last_mode] += t_out - self._last_time
        self._last_time = t_out
        self._last_mode = self._mode
        K_r, K_l = self._gains(t_out, self._fill(meas))
        plan = self._plan
        if plan is not None:
            cached = self._preview
            if cached is None or cached[0] is not plan:  # once per plan
                x, y, th = plan.preview(0.0, N_PREVIEW)
                cached = self._preview = (plan, tuple(x.tolist()), tuple(y.tolist()),
                                          _unwrap(th.tolist(), plan.start.theta))
            _, px, py, pth = cached
            tf, cost, margin = plan.tf, plan.cost, plan.margin
        else:
            m = self._last_meas or meas
            vals = [m.x, m.y, m.theta]
            vals = [v if math.isfinite(v) else 0.0 for v in vals]
            px, py, pth = ((vals[0],) * N_PREVIEW, (vals[1],) * N_PREVIEW, (vals[2],) * N_PREVIEW)
            tf = cost = margin = 0.0
        return ControlOutput(
            K_r=K_r, K_l=K_l, mode=self._mode, done=self._done, plan_tf=float(tf),
            plan_cost=float(cost), solve_time=self._solve_time,
            solve_iterations=self._solve_iterations, feasibility_margin=float(margin),
            replan_count=self._replan_count, fallback_count=self._fallback_count,
            overrun_count=self._overrun_count, preview_x=px, preview_y=py, preview_theta=pth,
        )


def _unwrap(theta: list, near: float) -> tuple:
    """``np.unwrap(theta)`` shifted by the multiple of 2 pi that brings its first value
    nearest to ``near`` [rad], in plain Python (a handful of values per step)."""
    two_pi = 2.0 * math.pi
    prev = theta[0]
    out = [prev]
    correction = 0.0
    for cur in theta[1:]:
        dd = cur - prev
        if abs(dd) >= math.pi:  # as numpy: jumps of at least pi are unwrapped
            dd_mod = (dd + math.pi) % two_pi - math.pi
            if dd_mod == -math.pi and dd > 0.0:
                dd_mod = math.pi
            correction += dd_mod - dd
        out.append(cur + correction)
        prev = cur
    shift = two_pi * round((near - out[0]) / two_pi)
    return tuple(v + shift for v in out)
