"""Passive braking laws of the controller: the safe fallback and the speed guard.

Both laws only ever brake: they output gains K >= 0, so the wheel torque tau = -K w
always opposes the wheel's motion (forwards or backwards) and takes energy out.

- :func:`fallback_gains` is what the controller commands when it has no plan it may
  follow (every mode infeasible, a solve failed or ran out of budget without a plan to
  keep, a measurement is NaN): brake towards the safe speed ``v_safe`` with at most the
  comfortable deceleration ``a_brake`` (a slower walker may speed up to it under the
  user's push, so one at rest can be started), hold that speed against the push and the
  slope, brake a wheel that rolls backwards with K_max, and damp the turning rate so the heading is kept as well as braking allows.
  The gains never fall below ``K_floor`` > 0: the brake is never released while the
  user pushes.
- :func:`guard_gains` is applied on top of every mode's gains: above ``v_max - 2 band``
  it adds the same braking to both wheels until the brakes absorb what is needed for
  v' = -a_brake (v - v_max + band) / band (at most a_brake of acceleration in the
  band below ``v_max - band``, a_brake of deceleration at ``v_max``), so the speed
  settles at ``v_max - band`` and the limit holds downhill and with a strong push as
  well, as long as one communication step cannot add more than ``band`` of speed
  (``band / h`` = 5 m/s^2 at h = 0.01 s) and the brakes are strong enough:
  2 tau_max / r of braking force (133 N for the paper's walker).

The braking force needed follows from eq. 9 of the paper with the measured force and
slope angle held: ``m v' = F - F_b - m g sin(theta) sin(alpha)``, and the braking force
``F_b = (tau_r + tau_l) / r`` of gains K on wheels rolling at w = v / r is
``2 K v / r^2`` (eq. 13-14). The plant saturates the torques at its own limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .._checks import value_problems
from ..walker.dynamics import WalkerParameters

__all__ = ["SafetySettings", "fallback_gains", "guard_gains"]

#: Wheel speed [rad/s] below which the fallback computes its gain as if the wheel
#: rolled this fast (a wheel nearly at rest needs no infinite gain).
_W_REST = 0.5


@dataclass(frozen=True)
class SafetySettings:
    """Parameters of the passive braking laws.

    Parameters
    ----------
    v_max : float
        Speed limit [m/s] in every mode; default 1.5 (a brisk walk, 5.4 km/h).
    v_safe : float
        Speed [m/s] the fallback brakes to and holds, <= ``v_max``; default 0.3.
    a_brake : float
        Comfortable deceleration [m/s^2] of the fallback and of the guard at the
        limit, > 0; default 0.5.
    band : float
        The guard starts braking this much [m/s] below ``v_max``, and the fallback
        reaches ``a_brake`` this much above ``v_safe``; > 0, default 0.05.
    heading_gain : float
        Rate [1/s] at which the fallback damps the turning rate; default 2.
    K_floor : float
        Smallest fallback gain [N m s/rad], > 0; default 0.01 (0.36 N of braking per
        wheel at 1 m/s).
    """

    v_max: float = 1.5
    v_safe: float = 0.3
    a_brake: float = 0.5
    band: float = 0.05
    heading_gain: float = 2.0
    K_floor: float = 0.01

    def problems(self) -> list:
        """One line per bad value (empty when all are good)."""
        out = value_problems([("v_max", self.v_max, "positive"),
                              ("v_safe", self.v_safe, "nonnegative"),
                              ("a_brake", self.a_brake, "positive"),
                              ("band", self.band, "positive"),
                              ("heading_gain", self.heading_gain, "nonnegative"),
                              ("K_floor", self.K_floor, "positive")])
        if self.v_safe > self.v_max:
            out.append(f"v_safe = {self.v_safe!r} must not exceed v_max = {self.v_max!r}")
        return out


def _braking_force(v_dot: float, F: float, sin_theta: float, sin_alpha: float,
                   params: WalkerParameters) -> float:
    """Braking force F_b [N] that gives the acceleration ``v_dot`` [m/s^2] (eq. 9)."""
    return F - params.m * params.g * sin_theta * sin_alpha - params.m * v_dot


def _clip(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else (hi if value > hi else value)


def fallback_gains(v: float, omega: float, theta: float, alpha: float, F: float, *,
                   settings: SafetySettings, params: WalkerParameters,
                   K_max: float) -> tuple:
    """Gains (K_r, K_l) [N m s/rad] of the safe fallback, within [K_floor, K_max].

    Parameters
    ----------
    v, omega, theta, alpha : float
        Measured speed [m/s], turning rate [rad/s], heading [rad], slope angle [rad];
        a non-finite value counts as unknown (speed: brake hard, K_max; angles and
        turning rate: 0).
    F : float
        Measured user force [N]; non-finite counts as the largest push the brakes must
        hold (K_max).
    settings : SafetySettings
    params : WalkerParameters
        The controller's copy of the walker parameters.
    K_max : float
        Gain limit [N m s/rad].
    """
    lo, hi = settings.K_floor, K_max
    if not (math.isfinite(v) and math.isfinite(F)):
        return hi, hi
    omega = omega if math.isfinite(omega) else 0.0
    sin_t = math.sin(theta) if math.isfinite(theta) else 0.0
    sin_a = math.sin(alpha) if math.isfinite(alpha) else 0.0
    # towards v_safe from either side, at most a_brake (a push below v_safe is let
    # through, above the floor, so a walker at rest can be started)
    v_dot = -settings.a_brake * _clip((v - settings.v_safe) / settings.band, -1.0, 1.0)
    F_b = _braking_force(v_dot, F, sin_t, sin_a, params)
    r, b = params.r, params.b
    tau_sum = -F_b * r                                           # tau_r + tau_l
    tau_diff = -params.I33 * settings.heading_gain * omega * r / b  # tau_r - tau_l
    out = []
    for tau, w in ((0.5 * (tau_sum + tau_diff), (v + b * omega) / r),
                   (0.5 * (tau_sum - tau_diff), (v - b * omega) / r)):
        # rolling backwards: brake hard; nearly at rest: no division by ~0
        K = hi if w < 0.0 else -tau / max(w, _W_REST)
        out.append(_clip(K, lo, hi))
    return tuple(out)


def guard_gains(K_r: float, K_l: float, v: float, omega: float, theta: float,
                alpha: float, F: float, *, settings: SafetySettings,
                params: WalkerParameters, K_max: float) -> tuple:
    """The gains (K_r, K_l) [N m s/rad] with the speed guard applied.

    Below ``v_max - 2 band`` (or with a non-finite measurement) the gains are returned
    unchanged. Above, the same increment dK >= 0 is added to both wheels so that the
    brakes absorb at least the braking force that gives v' = -a_brake min(1, (v - v_max
    + band) / band); the result is clipped to K_max.
    """
    v_from = settings.v_max - settings.band
    if not (v > v_from - settings.band and math.isfinite(v) and math.isfinite(F)
            and math.isfinite(omega) and math.isfinite(theta) and math.isfinite(alpha)):
        return K_r, K_l
    r, b = params.r, params.b
    v_dot = -settings.a_brake * min(1.0, (v - v_from) / settings.band)
    F_b = _braking_force(v_dot, F, math.sin(theta), math.sin(alpha), params)
    w_r, w_l = (v + b * omega) / r, (v - b * omega) / r
    # braking force of gains K: (K_r w_r + K_l w_l) / r; what is missing, spread evenly
    missing = F_b * r - (K_r * w_r + K_l * w_l)
    w_sum = w_r + w_l
    if missing <= 0.0 or w_sum <= 0.0:
        return K_r, K_l
    dK = missing / w_sum
    return min(K_r + dK, K_max), min(K_l + dK, K_max)
