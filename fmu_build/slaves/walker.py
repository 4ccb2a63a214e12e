"""walker.fmu: the walker plant of :mod:`walkassist.models.walker.dynamics` as an FMU.

Thin: the variables of ``docs/architecture.md``, the state kept between steps, and calls
to :func:`~walkassist.models.walker.dynamics.integrate` (RK4, sub-steps <= 2 ms).
The brake torques (and so ``P_brake``) respond directly to ``K_r``/``K_l`` (the wheel
drive runs much faster than any controller); every other output is a function of the
state only.
"""

from __future__ import annotations

import math

from ...models.walker import dynamics
from ...models.walker.dynamics import WalkerParameters
from ...models.slope import FlatSlope, LogisticSlope, PiecewiseCubicSlope
from ...errors import ParameterError
from ._walker_parameters import walker_model, walker_parameter_variables
from .base import Check, SlaveBase, VarType, input_, output, parameter

__all__ = ["WalkerSlave", "make_slope"]

_P = WalkerParameters()


def make_slope(slope_type: int, h: float, k: float, y0: float, table: str):
    """The slope of the FMU parameters: 0 flat, 1 logistic (h, k, y0), 2 table."""
    if slope_type == 0:
        return FlatSlope()
    if slope_type == 1:
        return LogisticSlope(h=h, k=k, y0=y0)
    if slope_type == 2:
        return PiecewiseCubicSlope.from_text(table)
    raise ParameterError(f"slope_type = {slope_type!r} must be 0 (flat), 1 (logistic) "
                         "or 2 (table)", variable="slope_type")


class WalkerSlave(SlaveBase):
    """The two-wheeled walker on a slope under the braking law tau = -K w (paper eq. 12-16)."""

    model_name = "walker"
    model_description = ("Walk-assist robot on a slope z(y), paper eq. 12-16 (parameter model: "
                         "'corrected' Lagrange equations, default, or 'paper' as printed), "
                         "braking law tau = -K * wheel speed saturated at tau_max; RK4 with "
                         "sub-steps <= 2 ms")
    can_get_and_set_fmu_state = True

    variables = (
        *walker_parameter_variables(),
        parameter("tau_max", _P.tau_max, "N.m", "Motor torque limit per wheel [N m]",
                  check=Check.NONNEGATIVE),
        parameter("slope_type", 0, None, "Slope profile: 0 flat, 1 logistic, 2 table",
                  type=VarType.INTEGER, min=0, max=2),
        parameter("slope_h", 0.2, "m", "Logistic slope: height h [m]"),
        parameter("slope_k", 2.0, "1/m", "Logistic slope: steepness k [1/m]"),
        parameter("slope_y0", 3.0, "m", "Logistic slope: position of the steepest point [m]"),
        parameter("slope_table", "", None,
                  "Table slope: 'y z; y z; ...' [m], joined by a C2 cubic spline",
                  type=VarType.STRING),
        parameter("x_start", 0.0, "m", "Initial x [m]"),
        parameter("y_start", 0.0, "m", "Initial y [m]"),
        parameter("theta_start", math.pi / 2, "rad", "Initial heading [rad]"),
        parameter("v_start", 1.0, "m/s", "Initial heading speed [m/s]"),
        parameter("omega_start", 0.0, "rad/s", "Initial turning rate [rad/s]"),
        input_("F", 0.0, "N", "User push force along the heading [N]"),
        input_("K_r", 0.0, "N.m.s/rad", "Right wheel braking gain [N m s/rad] (< 0 drives)"),
        input_("K_l", 0.0, "N.m.s/rad", "Left wheel braking gain [N m s/rad] (< 0 drives)"),
        output("x", "m", "Centre of mass x [m]"),
        output("y", "m", "Centre of mass y [m]"),
        output("z", "m", "Height of the ground z(y) [m]"),
        output("theta", "rad", "Heading from the world x axis [rad]"),
        output("v", "m/s", "Heading speed [m/s]"),
        output("omega", "rad/s", "Turning rate [rad/s]"),
        output("alpha", "rad", "Slope angle arctan(z'(y)) [rad]"),
        output("wheel_speed_r", "rad/s", "Right wheel angular speed (v + b omega)/r [rad/s]"),
        output("wheel_speed_l", "rad/s", "Left wheel angular speed (v - b omega)/r [rad/s]"),
        output("tau_r", "N.m", "Right motor torque -K_r w_r, saturated [N m]",
               depends_on=("K_r",)),
        output("tau_l", "N.m", "Left motor torque -K_l w_l, saturated [N m]",
               depends_on=("K_l",)),
        output("F_g", "N", "Gravity force along the heading m g sin(theta) sin(alpha) [N]"),
        output("P_brake", "W", "Motor power tau_r w_r + tau_l w_l [W] (< 0 braking)",
               depends_on=("K_r", "K_l")),
        output("E_dissipated", "J", "Energy taken out by the motors since start [J]"),
        output("E_injected", "J", "Energy put in by the motors since start [J]"),
    )

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._params = _P
        self._slope = FlatSlope()
        self._state = (0.0, 0.0, math.pi / 2, 1.0, 0.0, 0.0, 0.0)

    # The brake torques follow K_r, K_l at once (direct feedthrough): computed on get.
    def _make_getter(self, var):
        if var.name == "tau_r":
            return lambda: dynamics.brake_torque(self.K_r, self.wheel_speed_r,
                                                 self._params.tau_max)
        if var.name == "tau_l":
            return lambda: dynamics.brake_torque(self.K_l, self.wheel_speed_l,
                                                 self._params.tau_max)
        if var.name == "P_brake":
            return lambda: (dynamics.brake_torque(self.K_r, self.wheel_speed_r,
                                                  self._params.tau_max) * self.wheel_speed_r
                            + dynamics.brake_torque(self.K_l, self.wheel_speed_l,
                                                    self._params.tau_max) * self.wheel_speed_l)
        return super()._make_getter(var)

    def initialize(self) -> None:
        self._params = WalkerParameters(
            m=self.m, I11=self.I11, I22=self.I22, I33=self.I33, I13=self.I13,
            r=self.r, b=self.b, g=self.g, tau_max=self.tau_max,
            model=walker_model(self.model)).validate()
        self._slope = make_slope(self.slope_type, self.slope_h, self.slope_k,
                                 self.slope_y0, self.slope_table)
        self._state = (float(self.x_start), float(self.y_start), float(self.theta_start),
                       float(self.v_start), float(self.omega_start), 0.0, 0.0)
        self._update_outputs()

    def step(self, current_time: float, step_size: float) -> None:
        self._state = dynamics.integrate(self._state, step_size, self.F, self.K_r, self.K_l,
                                         self._params, self._slope)
        self._update_outputs()

    def _update_outputs(self) -> None:
        s = self._state
        self.x, self.y, self.theta, self.v, self.omega = s[:5]
        self.E_dissipated, self.E_injected = s[5], s[6]
        w = dynamics.wheel_outputs(s, self.K_r, self.K_l, self._params, self._slope)
        self.z, self.alpha = w.z, w.alpha
        self.wheel_speed_r, self.wheel_speed_l = w.wheel_speed_r, w.wheel_speed_l
        self.F_g = w.F_g

    def get_state(self) -> dict:
        return {"state": list(self._state), "F": self.F, "K_r": self.K_r, "K_l": self.K_l}

    def set_state(self, state: dict) -> None:
        self._state = tuple(float(v) for v in state["state"])
        self.F, self.K_r, self.K_l = state["F"], state["K_r"], state["K_l"]
        self._update_outputs()
