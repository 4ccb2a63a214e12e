"""controller.fmu: the flatness-MPC controller of :mod:`walkassist.models.controller`.

Thin: the variables of ``docs/architecture.md`` and calls to
:class:`~walkassist.models.controller.mpc.MPCController`. No direct feedthrough: each
``doStep(t, h)`` reads the measurement at ``t``, re-plans when due, and sets the plan's
gains at ``t + h/2``, the middle of the step over which a Gauss-Seidel master (the paper
system's algorithm: the controller is stepped before the walker) holds them. ``done``
is raised after the step whose end is nearest to the predicted goal-line crossing. Parameters are validated on leaving initialization mode (one
:class:`~walkassist.errors.ParameterError` naming every bad value). A non-finite
measurement is *not* an FMI error here: the controller enters its fallback mode and
logs the reason through FMI (status warning), and its outputs stay finite: the safe
braking of :mod:`~walkassist.models.controller.safety`.
"""

from __future__ import annotations

import math

from pythonfmu.enums import Fmi2Status

from ...models.controller.mpc import (N_PREVIEW, ControllerMode, ControllerSettings, Goal,
                                      Measurement, MPCController)
from ...models.controller.planner import Objective, PlannerSettings
from ...models.controller.safety import SafetySettings
from ...models.walker.dynamics import WalkerParameters
from ._walker_parameters import walker_model, walker_parameter_variables
from .base import Causality, Check, SlaveBase, VarType, input_, output, parameter

__all__ = ["ControllerSlave"]

_P = WalkerParameters()
_S = ControllerSettings()
_PL = PlannerSettings()
_SF = SafetySettings()
_INPUTS = ("x", "y", "theta", "v", "omega", "alpha", "z", "F")
_PREVIEW_NAMES = tuple((f"plan_x_{i}", f"plan_y_{i}", f"plan_theta_{i}")
                       for i in range(N_PREVIEW))


def _preview_outputs():
    out = []
    for i in range(N_PREVIEW):
        out.append(output(f"plan_x_{i}", "m", f"Plan preview point {i}: x [m]"))
        out.append(output(f"plan_y_{i}", "m", f"Plan preview point {i}: y [m]"))
        out.append(output(f"plan_theta_{i}", "rad", f"Plan preview point {i}: heading [rad]"))
    return tuple(out)


class ControllerSlave(SlaveBase):
    """Flatness-based MPC of the walker's brake gains (paper sections III-V)."""

    model_name = "controller"
    model_description = ("Flatness-based MPC of the walk-assist robot: re-plans passive, "
                         "passive with free heading, then active (paper eq. 26-27) every "
                         "period and outputs the planned brake gains")
    # the FMU state: the MPC supervisor whole (plan in use, pending plan, warm starts,
    # a solve in progress, retry waits, counters), pickled; its steps do not fail on
    # bad measurements (fallback), so they are not undone
    can_get_and_set_fmu_state = True
    state_attributes = ("_ctrl",)
    restore_failed_step = False

    variables = (
        parameter("goal_x", _S.goal.x, "m", "Goal x [m]"),
        parameter("goal_y", _S.goal.y, "m", "Goal y [m]"),
        parameter("goal_theta", _S.goal.theta, "rad", "Goal heading [rad]"),
        parameter("goal_v", _S.goal.v, "m/s", "Goal speed [m/s], > 0", check=Check.POSITIVE),
        parameter("goal_z", _S.goal.z, "m", "Ground height at the goal [m]"),
        parameter("goal_alpha", _S.goal.alpha, "rad", "Slope angle at the goal [rad]"),
        parameter("period", _S.period, "s", "Re-planning period [s], > 0",
                  check=Check.POSITIVE),
        parameter("tau_max", _P.tau_max, "N.m", "Torque limit of the plans per wheel [N m]",
                  check=Check.POSITIVE),
        parameter("K_max", _PL.K_max, "N.m.s/rad", "Gain limit |K| [N m s/rad]",
                  check=Check.POSITIVE),
        parameter("n_modes", _PL.n_modes, None, "Mode functions per flat output (eq. 22)",
                  type=VarType.INTEGER),
        parameter("n_grid", _PL.n_grid, None, "Constraint grid points of the optimiser",
                  type=VarType.INTEGER),
        parameter("objective", int(_PL.objective), None,
                  "Objective: 0 walking speed, 1 minimum time, 2 minimum active energy",
                  type=VarType.INTEGER, min=0, max=2),
        parameter("compute_latency", _S.compute_latency, "s",
                  "Delay before a new plan is applied [s], >= 0", check=Check.NONNEGATIVE),
        parameter("v_max", _SF.v_max, "m/s",
                  "Speed limit in every mode [m/s] (plans and speed guard)",
                  check=Check.POSITIVE),
        parameter("v_safe", _SF.v_safe, "m/s",
                  "Speed the fallback brakes to and holds [m/s], <= v_max",
                  check=Check.NONNEGATIVE),
        parameter("a_brake", _SF.a_brake, "m/s2",
                  "Comfortable deceleration of the fallback and the speed guard [m/s2]",
                  check=Check.POSITIVE),
        parameter("horizon", _S.horizon, "m",
                  "Receding horizon [m]: farther than 1.5 horizons from the goal a plan ends "
                  "one horizon ahead on the line to it (0: always to the goal)",
                  check=Check.NONNEGATIVE),
        parameter("speed_band", 0.0, "m/s",
                  "Hard band of the planned speed about goal_v [m/s], the paper's constant "
                  "walking speed (0: none)", check=Check.NONNEGATIVE),
        parameter("evaluation_budget", _S.evaluation_budget, None,
                  "Evaluations a re-planning cascade may do (0: unlimited; deterministic)",
                  type=VarType.INTEGER),
        parameter("replan_iterations", _S.replan_iterations, None,
                  "SLSQP iterations of a warm re-plan per period before its iterate may "
                  "become the plan (a real-time iteration; 0: until converged)",
                  type=VarType.INTEGER),
        parameter("time_budget", _S.time_budget, "s",
                  "CPU time a re-planning cascade may take [s] (0: unlimited)",
                  check=Check.NONNEGATIVE),
        *walker_parameter_variables("controller's copy"),
        input_("x", 0.0, "m", "Measured x [m]"),
        input_("y", 0.0, "m", "Measured y [m]"),
        input_("theta", math.pi / 2, "rad", "Measured heading [rad]"),
        input_("v", 1.0, "m/s", "Measured heading speed [m/s]"),
        input_("omega", 0.0, "rad/s", "Measured turning rate [rad/s]"),
        input_("alpha", 0.0, "rad", "Measured slope angle [rad]"),
        input_("z", 0.0, "m", "Measured height [m]"),
        input_("F", 0.0, "N", "Measured user force [N]"),
        output("K_r", "N.m.s/rad", "Right wheel gain [N m s/rad] (< 0 drives)"),
        output("K_l", "N.m.s/rad", "Left wheel gain [N m s/rad] (< 0 drives)"),
        output("mode", None, "0 passive, 1 passive free heading, 2 active, 3 fallback, 4 done",
               type=VarType.INTEGER),
        output("done", None, "Stop signal: goal line crossed or plan finished",
               type=VarType.BOOLEAN),
        output("plan_tf", "s", "Duration of the plan in use [s]"),
        output("plan_cost", None, "Objective value of the plan in use"),
        output("solve_time", "s", "Wall time of the last re-planning cascade [s]"),
        output("solve_iterations", None, "SLSQP iterations of the last cascade",
               type=VarType.INTEGER),
        output("feasibility_margin", None,
               "Smallest scaled constraint of the plan in use on the verification grid"),
        output("replan_count", None, "Re-planning cascades so far", type=VarType.INTEGER),
        output("fallback_count", None, "Steps that fell back so far", type=VarType.INTEGER),
        output("overrun_count", None,
               "Re-planning cascades that ran out of their budget so far (the plan in use "
               "was kept, or the fallback braked)", type=VarType.INTEGER),
    ) + _preview_outputs()

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._ctrl: MPCController | None = None

    # Measurements may be NaN: the controller falls back instead of failing the call.
    def _make_setter(self, var):
        if var.causality is Causality.INPUT and var.type is VarType.REAL:
            name = var.name
            return lambda value: setattr(self, name, float(value))
        return super()._make_setter(var)

    def initialize(self) -> None:
        try:
            objective = Objective(int(self.objective))
        except ValueError:
            objective = int(self.objective)  # reported by validate()
        settings = ControllerSettings(
            goal=Goal(self.goal_x, self.goal_y, self.goal_theta, self.goal_v, self.goal_z,
                      self.goal_alpha),
            period=self.period,
            params=WalkerParameters(m=self.m, I11=self.I11, I22=self.I22, I33=self.I33,
                                    I13=self.I13, r=self.r, b=self.b, g=self.g,
                                    tau_max=self.tau_max, model=walker_model(self.model)),
            planner=PlannerSettings(n_modes=int(self.n_modes), n_grid=int(self.n_grid),
                                    n_check=max(200, 4 * int(self.n_grid)),
                                    K_max=self.K_max, objective=objective,
                                    speed_band=(self.speed_band if self.speed_band > 0.0
                                                else math.inf)),
            compute_latency=self.compute_latency,
            safety=SafetySettings(v_max=self.v_max, v_safe=self.v_safe, a_brake=self.a_brake),
            horizon=self.horizon,
            evaluation_budget=int(self.evaluation_budget),
            replan_iterations=int(self.replan_iterations),
            time_budget=self.time_budget,
        )
        self._ctrl = MPCController(settings)  # validates: ParameterError names the values
        self.K_r = self.K_l = 0.0
        self.mode = int(ControllerMode.PASSIVE)
        self.done = False
        for i in range(N_PREVIEW):
            setattr(self, f"plan_x_{i}", _finite(self.x))
            setattr(self, f"plan_y_{i}", _finite(self.y))
            setattr(self, f"plan_theta_{i}", _finite(self.theta))

    def step(self, current_time: float, step_size: float) -> None:
        meas = Measurement(*(float(getattr(self, n)) for n in _INPUTS))
        # a Gauss-Seidel master applies these outputs over [t, t + h]: its middle
        out = self._ctrl.step(current_time, meas, output_time=current_time + 0.5 * step_size,
                              stop_time=current_time + step_size)
        for event in self._ctrl.pop_events():
            status = Fmi2Status.warning if event.level == "warning" else Fmi2Status.ok
            self.log(f"t={event.time:.6g} s: {event.message}", status)
        self.K_r, self.K_l = out.K_r, out.K_l
        self.mode = int(out.mode)
        self.done = bool(out.done)
        self.plan_tf, self.plan_cost = out.plan_tf, out.plan_cost
        self.solve_time, self.solve_iterations = out.solve_time, int(out.solve_iterations)
        self.feasibility_margin = out.feasibility_margin
        self.replan_count, self.fallback_count = int(out.replan_count), int(out.fallback_count)
        self.overrun_count = int(out.overrun_count)
        for (nx, ny, nth), px, py, pth in zip(_PREVIEW_NAMES, out.preview_x, out.preview_y,
                                              out.preview_theta):
            setattr(self, nx, px)
            setattr(self, ny, py)
            setattr(self, nth, pth)


def _finite(value: float) -> float:
    return float(value) if math.isfinite(value) else 0.0
