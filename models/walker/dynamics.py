"""Equations of motion of the walker on a slope z(y), paper eq. 12-16.

State ``(x, y, theta, v, omega, e_dissipated, e_injected)``; the height z and the slope
angle alpha are functions of y and are not integrated (they cannot drift). The braking
law tau = -K * wheel speed (eq. 13-14) acts inside the plant, saturated at the motor
torque limit.

Two models (:class:`WalkerModel`, ``WalkerParameters.model``):

- ``PAPER``: eq. 12 as printed, all its terms (gravity along the heading, the
  alpha-dot terms of omega-dot with I11, I22 and I13);
- ``CORRECTED`` (default): the Lagrange equations of the same rigid body under the same
  no-slip constraint (``docs/plant.md`` derives them). The yaw equation is eq. 11 with
  ``I13 cos(theta) alpha''`` where the paper prints ``- I13 alpha' sin(theta) omega``,
  and the speed equation gains ``kappa dp/dt`` (p = dT/d(alpha') the momentum of the
  slope rotation, kappa = alpha' / v), which couples v' and omega' through a symmetric
  mass matrix. With F = tau = 0 this model conserves :func:`mechanical_energy`; the
  paper's does not on a curved slope while turning. On flat ground and on a slope of
  constant angle (z'' = z''' = 0) both are the same equations.

Integration: classical fourth-order Runge-Kutta with equal sub-steps no longer than
``max_substep`` (default 2 ms), so that a communication step of any length up to
0.1 s is integrated with a local error far below the controller's tolerances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

from .._checks import value_problems
from ..slope import FlatSlope, Slope
from ...errors import ParameterError

__all__ = [
    "WalkerModel",
    "WalkerParameters",
    "WalkerState",
    "WheelOutputs",
    "derivatives",
    "wheel_outputs",
    "brake_torque",
    "integrate",
    "mechanical_energy",
    "STATE_NAMES",
]

#: Names of the integrated state, in order.
STATE_NAMES = ("x", "y", "theta", "v", "omega", "e_dissipated", "e_injected")


class WalkerModel(Enum):
    """Which equations of motion (FMU parameter ``model``, by value)."""

    #: Eq. 11-12 as printed in the paper (kept for the reproduction).
    PAPER = "paper"
    #: The Lagrange equations with the no-slip constraint (docs/plant.md): energy-conserving.
    CORRECTED = "corrected"


@dataclass(frozen=True)
class WalkerParameters:
    """Physical parameters, defaults from the paper's section VI.

    Parameters
    ----------
    m : float
        Mass [kg].
    I11, I22, I33, I13 : float
        Body inertia entries [kg m^2] (I12 = I23 = 0 by symmetry).
    r : float
        Wheel radius [m].
    b : float
        Half the distance between the wheels [m].
    g : float
        Gravity [m/s^2].
    tau_max : float
        Motor torque limit per wheel [N m]; the braking law saturates there.
    model : WalkerModel
        Equations of motion; default :attr:`WalkerModel.CORRECTED`.
    """

    m: float = 25.0
    I11: float = 2.0
    I22: float = 1.5
    I33: float = 3.0
    I13: float = 0.2
    r: float = 0.075
    b: float = 0.4
    g: float = 9.81
    tau_max: float = 5.0
    model: WalkerModel = WalkerModel.CORRECTED

    def validate(self) -> "WalkerParameters":
        """Raise :class:`~walkassist.errors.ParameterError` naming every bad value."""
        problems = value_problems(
            [(n, getattr(self, n), "positive") for n in ("m", "I33", "r", "b")]
            + [(n, getattr(self, n), "finite") for n in ("I11", "I22", "I13", "g")])
        if not (self.tau_max >= 0.0):  # also catches NaN
            problems.append(f"tau_max = {self.tau_max!r} must be >= 0")
        if not isinstance(self.model, WalkerModel):
            problems.append(f"model = {self.model!r} must be one of "
                            f"{', '.join(repr(m.value) for m in WalkerModel)}")
        if problems:
            raise ParameterError("non-physical walker parameters", problems=problems,
                                 variable=problems[0].split(" ")[0])
        return self


@dataclass
class WalkerState:
    """Integrated state of the walker.

    Attributes
    ----------
    x, y : float
        Position of the centre of mass in the world plane [m].
    theta : float
        Heading [rad], measured from the world x axis.
    v : float
        Heading speed [m/s].
    omega : float
        Turning rate [rad/s].
    e_dissipated, e_injected : float
        Energy taken out of / put into the wheels by the motors since t = 0 [J].
    """

    x: float = 0.0
    y: float = 0.0
    theta: float = math.pi / 2
    v: float = 0.0
    omega: float = 0.0
    e_dissipated: float = 0.0
    e_injected: float = 0.0

    def as_tuple(self) -> tuple:
        return (self.x, self.y, self.theta, self.v, self.omega,
                self.e_dissipated, self.e_injected)


class WheelOutputs(NamedTuple):
    """Algebraic outputs at one instant.

    Attributes
    ----------
    z : float
        Height [m]. alpha : slope angle [rad]. alpha_dot : its rate [rad/s].
    wheel_speed_r, wheel_speed_l : float
        Wheel angular speeds [rad/s] (eq. 14).
    tau_r, tau_l : float
        Motor torques [N m] after saturation.
    F_g : float
        Gravity force along the heading, m g sin(theta) sin(alpha) [N] (opposes motion
        when positive).
    power_r, power_l : float
        Mechanical power of each motor, tau * wheel speed [W]; negative when braking.
    """

    z: float
    alpha: float
    alpha_dot: float
    wheel_speed_r: float
    wheel_speed_l: float
    tau_r: float
    tau_l: float
    F_g: float
    power_r: float
    power_l: float


def _clip(value: float, limit: float) -> float:
    return limit if value > limit else (-limit if value < -limit else value)


def brake_torque(K: float, wheel_speed: float, tau_max: float) -> float:
    """Braking law of one wheel, eq. 13, saturated: clip(-K w, -tau_max, tau_max) [N m]."""
    return _clip(-K * wheel_speed, tau_max)


def wheel_outputs(state: tuple, K_r: float, K_l: float,
                  params: WalkerParameters, slope: Slope) -> WheelOutputs:
    """Slope, wheel speeds, saturated braking torques and powers at one state.

    Parameters
    ----------
    state : tuple of float
        ``(x, y, theta, v, omega, ...)`` as in :data:`STATE_NAMES`.
    K_r, K_l : float
        Braking gains [N m s/rad]; K >= 0 brakes, K < 0 drives.
    """
    _, y, theta, v, omega = state[:5]
    z, dz, d2z, _ = slope.derivatives(y)
    sec2 = 1.0 + dz * dz
    cos_a = 1.0 / math.sqrt(sec2)
    sin_a = dz * cos_a
    sin_t = math.sin(theta)
    alpha_dot = d2z / sec2 * v * sin_t * cos_a
    w_r = (v + params.b * omega) / params.r
    w_l = (v - params.b * omega) / params.r
    tau_r = _clip(-K_r * w_r, params.tau_max)
    tau_l = _clip(-K_l * w_l, params.tau_max)
    return WheelOutputs(
        z=z, alpha=math.atan(dz), alpha_dot=alpha_dot,
        wheel_speed_r=w_r, wheel_speed_l=w_l, tau_r=tau_r, tau_l=tau_l,
        F_g=params.m * params.g * sin_t * sin_a,
        power_r=tau_r * w_r, power_l=tau_l * w_l,
    )


def derivatives(state: tuple, F: float, K_r: float, K_l: float,
                params: WalkerParameters, slope: Slope) -> tuple:
    """Time derivative of the state, eq. 12 with eq. 13-14.

    Parameters
    ----------
    state : tuple of float
        ``(x, y, theta, v, omega, e_dissipated, e_injected)``.
    F : float
        User push force along the heading [N].
    K_r, K_l : float
        Braking gains [N m s/rad].
    params : WalkerParameters
    slope : Slope

    Returns
    -------
    tuple of float
        Derivatives in the order of :data:`STATE_NAMES`.
    """
    _, y, theta, v, omega = state[:5]
    p = params
    _, dz, d2z, d3z = slope.derivatives(y)
    sec2 = 1.0 + dz * dz
    cos_a = 1.0 / math.sqrt(sec2)
    sin_a = dz * cos_a
    sin_t = math.sin(theta)
    cos_t = math.cos(theta)
    y_dot = v * sin_t * cos_a
    alpha_dot = d2z / sec2 * y_dot
    w_r = (v + p.b * omega) / p.r
    w_l = (v - p.b * omega) / p.r
    tau_r = _clip(-K_r * w_r, p.tau_max)
    tau_l = _clip(-K_l * w_l, p.tau_max)
    if p.model is WalkerModel.PAPER:
        v_dot = (tau_r + tau_l) / (p.m * p.r) + F / p.m - p.g * sin_t * sin_a
        omega_dot = (p.b * (tau_r - tau_l) / (p.I33 * p.r)
                     - alpha_dot * alpha_dot * cos_t * sin_t * (p.I11 - p.I22) / p.I33
                     - alpha_dot * sin_t * omega * p.I13 / p.I33)
    else:
        v_dot, omega_dot = _lagrange_accelerations(
            v, omega, sin_t, cos_t, dz, d2z, d3z, cos_a, sin_a,
            F + (tau_r + tau_l) / p.r, p.b * (tau_r - tau_l) / p.r, p)
    power_r = tau_r * w_r
    power_l = tau_l * w_l
    e_diss_dot = max(-power_r, 0.0) + max(-power_l, 0.0)
    e_inj_dot = max(power_r, 0.0) + max(power_l, 0.0)
    return (v * cos_t, y_dot, omega, v_dot, omega_dot, e_diss_dot, e_inj_dot)


def _lagrange_accelerations(v, omega, sin_t, cos_t, dz, d2z, d3z, cos_a, sin_a,
                            force, moment, p: WalkerParameters) -> tuple:
    """(v', omega') of the corrected model: the mass matrix solved in closed form.

    ``force`` = F + (tau_r + tau_l) / r [N] along the heading, ``moment`` =
    b (tau_r - tau_l) / r [N m] about the body z' axis. With a = z'' / (1 + z'^2)
    (d alpha / dy), kappa = a sin(theta) cos(alpha) (alpha' = kappa v), J = I11 cos^2 +
    I22 sin^2 and alpha'' = A0 + kappa v':

        (m + J kappa^2) v' + I13 cos kappa omega' = force - m g sin sin(alpha)
            - kappa (J A0 + 2 (I22 - I11) sin cos omega alpha' - I13 omega^2 sin)
        I13 cos kappa v' + I33 omega' = moment - (I11 - I22) cos sin alpha'^2 - I13 cos A0
    """
    sec2 = 1.0 + dz * dz
    a = d2z / sec2
    a_y = d3z / sec2 - 2.0 * dz * d2z * d2z / (sec2 * sec2)
    y_dot = v * sin_t * cos_a
    kappa = a * sin_t * cos_a
    alpha_dot = kappa * v
    A0 = a_y * y_dot * y_dot + a * v * cos_a * (cos_t * omega - sin_t * dz * alpha_dot)
    J = p.I11 * cos_t * cos_t + p.I22 * sin_t * sin_t
    M11 = p.m + J * kappa * kappa
    M12 = p.I13 * cos_t * kappa
    R1 = (force - p.m * p.g * sin_t * sin_a
          - kappa * (J * A0 + 2.0 * (p.I22 - p.I11) * sin_t * cos_t * omega * alpha_dot
                     - p.I13 * omega * omega * sin_t))
    R2 = moment - (p.I11 - p.I22) * cos_t * sin_t * alpha_dot * alpha_dot - p.I13 * cos_t * A0
    det = M11 * p.I33 - M12 * M12  # > 0: the kinetic energy is positive definite
    return (p.I33 * R1 - M12 * R2) / det, (M11 * R2 - M12 * R1) / det


def mechanical_energy(state: tuple, params: WalkerParameters, slope: Slope) -> float:
    """Kinetic plus potential energy of the rigid body [J].

    ``m v^2 / 2 + (J alpha'^2 + I33 omega^2 + 2 I13 cos(theta) alpha' omega) / 2 + m g z``
    with J = I11 cos^2(theta) + I22 sin^2(theta): the body's angular velocity in its
    own axes is (alpha' cos(theta), -alpha' sin(theta), omega) (eq. 5). The corrected
    model conserves it with F = tau = 0; what the brakes take is ``e_dissipated``.
    """
    _, y, theta, v, omega = state[:5]
    p = params
    z, dz, d2z, _ = slope.derivatives(y)
    sec2 = 1.0 + dz * dz
    sin_t, cos_t = math.sin(theta), math.cos(theta)
    alpha_dot = d2z / sec2 * v * sin_t / math.sqrt(sec2)
    J = p.I11 * cos_t * cos_t + p.I22 * sin_t * sin_t
    return (0.5 * p.m * v * v
            + 0.5 * (J * alpha_dot * alpha_dot + p.I33 * omega * omega
                     + 2.0 * p.I13 * cos_t * alpha_dot * omega)
            + p.m * p.g * z)


def _step_rhs(F: float, K_r: float, K_l: float, p: WalkerParameters, slope: Slope):
    """The right-hand side of :func:`derivatives` with the inputs of one step bound.

    Same equations, constants folded once per step and the flat ground special-cased:
    this runs 20 times per 0.01 s step (tested equal to :func:`derivatives`).
    """
    b, inv_r, tau_max, g = p.b, 1.0 / p.r, p.tau_max, p.g
    a_F, inv_mr = F / p.m, 1.0 / (p.m * p.r)
    k_w, k_11, k_13 = p.b / (p.I33 * p.r), (p.I11 - p.I22) / p.I33, p.I13 / p.I33
    flat = isinstance(slope, FlatSlope)
    paper = p.model is WalkerModel.PAPER
    slope_at = slope.derivatives
    sin, cos, sqrt = math.sin, math.cos, math.sqrt

    def rhs(y, theta, v, omega):
        sin_t, cos_t = sin(theta), cos(theta)
        w_r = (v + b * omega) * inv_r
        w_l = (v - b * omega) * inv_r
        tr = -K_r * w_r
        tr = tau_max if tr > tau_max else (-tau_max if tr < -tau_max else tr)
        tl = -K_l * w_l
        tl = tau_max if tl > tau_max else (-tau_max if tl < -tau_max else tl)
        if flat:
            y_dot = v * sin_t
            v_dot = (tr + tl) * inv_mr + a_F
            om_dot = k_w * (tr - tl)
        else:
            _, dz, d2z, d3z = slope_at(y)
            sec2 = 1.0 + dz * dz
            cos_a = 1.0 / sqrt(sec2)
            y_dot = v * sin_t * cos_a
            if paper:
                ad = d2z / sec2 * y_dot
                v_dot = (tr + tl) * inv_mr + a_F - g * sin_t * dz * cos_a
                om_dot = (k_w * (tr - tl) - ad * ad * cos_t * sin_t * k_11
                          - ad * sin_t * omega * k_13)
            else:
                v_dot, om_dot = _lagrange_accelerations(
                    v, omega, sin_t, cos_t, dz, d2z, d3z, cos_a, dz * cos_a,
                    F + (tr + tl) * inv_r, b * (tr - tl) * inv_r, p)
        pr, pl = tr * w_r, tl * w_l
        e_diss = (-pr if pr < 0.0 else 0.0) + (-pl if pl < 0.0 else 0.0)
        e_inj = (pr if pr > 0.0 else 0.0) + (pl if pl > 0.0 else 0.0)
        return v * cos_t, y_dot, omega, v_dot, om_dot, e_diss, e_inj

    return rhs


def integrate(state: tuple, dt: float, F: float, K_r: float, K_l: float,
              params: WalkerParameters, slope: Slope, *, max_substep: float = 2e-3) -> tuple:
    """Advance the state by ``dt`` [s] with inputs held constant (zero-order hold).

    Classical RK4 with ``ceil(dt / max_substep)`` equal sub-steps.

    Returns
    -------
    tuple of float
        The state at the end of the step.
    """
    if dt <= 0.0:
        return tuple(state)
    n = max(1, math.ceil(dt / max_substep - 1e-9))
    h = dt / n
    h2 = 0.5 * h
    h6 = h / 6.0
    f = _step_rhs(F, K_r, K_l, params, slope)
    x, y, th, v, om, ed, ei = state
    for _ in range(n):
        # Unrolled over the states: this loop runs thousands of times per run.
        a = f(y, th, v, om)
        b = f(y + h2 * a[1], th + h2 * a[2], v + h2 * a[3], om + h2 * a[4])
        c = f(y + h2 * b[1], th + h2 * b[2], v + h2 * b[3], om + h2 * b[4])
        d = f(y + h * c[1], th + h * c[2], v + h * c[3], om + h * c[4])
        x += h6 * (a[0] + 2.0 * (b[0] + c[0]) + d[0])
        y += h6 * (a[1] + 2.0 * (b[1] + c[1]) + d[1])
        th += h6 * (a[2] + 2.0 * (b[2] + c[2]) + d[2])
        v += h6 * (a[3] + 2.0 * (b[3] + c[3]) + d[3])
        om += h6 * (a[4] + 2.0 * (b[4] + c[4]) + d[4])
        ed += h6 * (a[5] + 2.0 * (b[5] + c[5]) + d[5])
        ei += h6 * (a[6] + 2.0 * (b[6] + c[6]) + d[6])
    return (x, y, th, v, om, ed, ei)
