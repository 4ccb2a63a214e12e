"""In-process closed loop of the controller and the walker model (no FMI).

Used by the tests and ``bench/planner.py`` to run the paper's four cases and the cases
of the scenario library (the same goals, users and grounds as the shipped scenarios of
:mod:`walkassist.app.scenarios`) quickly: the
walker is integrated with :func:`~walkassist.models.walker.dynamics.integrate` at a fixed
step with the controller's gains held over each step; the user force is
F(t) = f_m (1 + ripple sin(pi t / 2)) (paper section VI, ripple 0.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..goal import goal_errors
from ..slope import FlatSlope, LogisticSlope, Slope
from ..walker.dynamics import WalkerParameters, integrate, wheel_outputs
from .mpc import ControllerMode, ControllerSettings, Goal, Measurement, MPCController
from .safety import SafetySettings

__all__ = ["PaperCase", "PAPER_CASES", "LIBRARY_CASES", "ClosedLoopResult",
           "run_closed_loop"]


@dataclass(frozen=True)
class PaperCase:
    """A closed-loop case: one of the paper's (section VI) or of the scenario library.

    Parameters
    ----------
    name : str
    f_m : float
        Mean user force [N].
    hill_height : float
        Height h [m] of the logistic hill z = h / (1 + exp(-2 (y - 3))); 0 for flat ground
        (the paper's hill has h = 0.2 m; negative: downhill).
    goal : tuple of float
        Goal (x [m], y [m], heading [rad]), at 1 m/s; default the paper's (6, 6, pi/2).
    start : tuple of float
        Initial (x, y, theta, v, omega); default the paper's (0, 0, pi/2, 1 m/s, 0).
    t_max : float
        Time limit of the run [s]; default 30.
    v_max : float, optional
        The controller's speed limit [m/s]; default the controller's default.
    """

    name: str
    f_m: float
    hill_height: float = 0.0
    goal: tuple = (6.0, 6.0, math.pi / 2)
    start: tuple = (0.0, 0.0, math.pi / 2, 1.0, 0.0)
    t_max: float = 30.0
    v_max: float | None = None

    def slope(self) -> Slope:
        """The ground of the case."""
        if self.hill_height:
            return LogisticSlope(self.hill_height, 2.0, 3.0)
        return FlatSlope()

    def goal_state(self) -> Goal:
        """The goal at 1 m/s, with the ground's height and slope angle there."""
        x, y, theta = self.goal
        z, dz, _, _ = self.slope().derivatives(float(y))
        return Goal(x, y, theta, 1.0, float(z), float(math.atan(dz)))


#: The four cases: flat with 6, 10, 16 N, and 16 N on the hill.
PAPER_CASES = (
    PaperCase("flat-6", 6.0),
    PaperCase("flat-10", 10.0),
    PaperCase("flat-16", 16.0),
    PaperCase("hill-16", 16.0, hill_height=0.2),
)

#: The scenario library beyond the paper (``app/scenarios.py`` ships the same cases):
#: long corridors, a U-turn, a weak user on a steep hill, a downhill walk with a strong
#: push, a sharp final heading with a weak user, a start at rest.
LIBRARY_CASES = (
    PaperCase("corridor-100", 16.0, goal=(6.0, 100.0, math.pi / 2), t_max=130.0),
    PaperCase("corridor-300", 16.0, goal=(6.0, 300.0, math.pi / 2), t_max=350.0),
    PaperCase("corridor-2000", 16.0, goal=(6.0, 2000.0, math.pi / 2), t_max=2200.0),
    PaperCase("u-turn", 10.0, goal=(3.0, -3.0, -math.pi / 2)),
    PaperCase("weak-user-hill", 4.0, hill_height=0.5),
    PaperCase("downhill", 60.0, hill_height=-0.5, v_max=1.05),
    PaperCase("sharp-heading", 2.0, goal=(6.0, 6.0, 2.2)),
    PaperCase("start-at-rest", 10.0, start=(0.0, 0.0, math.pi / 2, 0.0, 0.0)),
)


@dataclass
class ClosedLoopResult:
    """Time series of one closed-loop run.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Simulation time [s].
    state : ndarray, shape (n, 7)
        Walker state (x, y, theta, v, omega, e_dissipated, e_injected).
    K_r, K_l : ndarray, shape (n,)
        Gains applied over the step starting at ``time`` [N m s/rad].
    tau_r, tau_l : ndarray, shape (n,)
        Wheel torques at ``time`` [N m].
    mode : ndarray of int, shape (n,)
        Controller mode at ``time``.
    done : bool
        Whether the controller signalled done.
    mode_time : dict
        Time spent in each controller mode [s], keyed by mode name.
    replan_times : list of float
        Wall time of every re-planning cascade [s].
    replan_cpu_times : list of float
        CPU time of every re-planning cascade [s].
    replan_evaluations : list of float
        Evaluations of every re-planning cascade, as its budget counts them [-].
    events : list of ControllerEvent
    plans : list of Plan
        Every plan the controller adopted, in order (``record_plans``; else empty).
    """

    time: np.ndarray
    state: np.ndarray
    K_r: np.ndarray
    K_l: np.ndarray
    tau_r: np.ndarray
    tau_l: np.ndarray
    mode: np.ndarray
    done: bool
    mode_time: dict
    replan_times: list
    replan_cpu_times: list
    replan_evaluations: list
    events: list = field(default_factory=list)
    plans: list = field(default_factory=list)

    def final_error(self, goal: Goal) -> tuple:
        """(distance [m], heading error [rad]) of the last state from the goal."""
        x, y, th = self.state[-1, :3]
        dist, dth = goal_errors(x, y, th, goal.x, goal.y, goal.theta)
        return dist, abs(dth)


def run_closed_loop(case: PaperCase, *, settings: ControllerSettings | None = None,
                    dt: float = 0.01, t_max: float | None = None, ripple: float = 0.2,
                    start=None, plant: WalkerParameters | None = None,
                    record_plans: bool = False) -> ClosedLoopResult:
    """Run the controller against the walker model until done or ``t_max``.

    Parameters
    ----------
    case : PaperCase
    settings : ControllerSettings, optional
        Default: the case's goal at 1 m/s with the goal's height and slope angle taken
        from the case's ground (:meth:`PaperCase.goal_state`).
    dt : float
        Integration and communication step [s], default 0.01.
    t_max : float, optional
        Time limit [s], default the case's.
    ripple : float
        Relative ripple of the user force, default 0.2.
    start : tuple of float, optional
        Initial (x, y, theta, v, omega), default the case's.
    plant : WalkerParameters, optional
        The walker's parameters and model (default: the defaults); the controller's copy
        is ``settings.params``, default the same.
    record_plans : bool
        Keep every plan the controller adopted in ``plans`` (default False).

    Returns
    -------
    ClosedLoopResult
    """
    slope = case.slope()
    params = WalkerParameters() if plant is None else plant
    if settings is None:
        safety = SafetySettings() if case.v_max is None else SafetySettings(v_max=case.v_max)
        settings = ControllerSettings(goal=case.goal_state(), params=params, safety=safety)
    start = case.start if start is None else start
    t_max = case.t_max if t_max is None else t_max
    ctrl = MPCController(settings)
    if record_plans:
        ctrl.plan_log = []
    state = tuple(start) + (0.0, 0.0)
    n_max = int(round(t_max / dt))
    times, states, Kr, Kl, taur, taul, modes = [], [], [], [], [], [], []
    done = False
    for i in range(n_max + 1):
        t = i * dt
        F = case.f_m * (1.0 + ripple * math.sin(math.pi * t / 2.0))
        z, dz, _, _ = slope.derivatives(state[1])
        meas = Measurement(state[0], state[1], state[2], state[3], state[4],
                           float(math.atan(dz)), float(z), F)
        out = ctrl.step(t, meas)
        wo = wheel_outputs(state, out.K_r, out.K_l, params, slope)
        times.append(t)
        states.append(state)
        Kr.append(out.K_r)
        Kl.append(out.K_l)
        taur.append(wo.tau_r)
        taul.append(wo.tau_l)
        modes.append(int(out.mode))
        if out.done:
            done = True
            break
        state = integrate(state, dt, F, out.K_r, out.K_l, params, slope)
    return ClosedLoopResult(
        time=np.array(times), state=np.array(states), K_r=np.array(Kr), K_l=np.array(Kl),
        tau_r=np.array(taur), tau_l=np.array(taul), mode=np.array(modes), done=done,
        mode_time={m.name.lower(): ctrl.mode_time[m] for m in ControllerMode},
        replan_times=list(ctrl.replan_times), replan_cpu_times=list(ctrl.replan_cpu_times),
        replan_evaluations=list(ctrl.replan_evaluations),
        events=list(ctrl.events), plans=ctrl.plan_log or [],
    )
