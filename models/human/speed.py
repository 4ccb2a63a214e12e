"""A closed-loop user who pushes the walker to keep a preferred speed.

The law (all in SI units), with the walker's heading speed v as input::

    e      = v_ref - v                               speed error [m/s]
    u      = K_p e + K_i q                           commanded push [N]
    u_sat  = min(max(u, 0), F_max)                   a user never pulls, never exceeds F_max
    dq/dt  = e, except while u is saturated and e drives it further (anti-windup)
    dF/dt  = (u_sat - F) / T_m                       first-order muscle lag [N/s]
    output F                                         0 <= F <= F_max

State ``(q, F)``: the integral of the speed error [m] and the muscle force [N]. The
output F is a state, so it does not depend directly on the input v (no algebraic loop
with the walker). At start q = F_start / K_i (K_i > 0) so that the command equals the
initial force F_start when the walker runs at v_ref.

Unsaturated, the law is linear: F(s) = (K_p s + K_i) / (s (T_m s + 1)) E(s), see
:func:`transfer_function`; for a constant error e from (q0, F0) over t (no saturation),
u(t) = u0 + K_i e t and F(t) = u(t) - K_i e T_m + (F0 - u0 + K_i e T_m) exp(-t / T_m)
(:func:`response_constant_error`).

Integration inside a step: v held constant, classical RK4 with sub-steps <= 2 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...errors import ParameterError
from .._checks import value_problems

__all__ = [
    "SpeedUserParameters",
    "force_command",
    "derivatives",
    "initial_state",
    "integrate",
    "transfer_function",
    "response_constant_error",
]


@dataclass(frozen=True)
class SpeedUserParameters:
    """Parameters of the speed-keeping user.

    Parameters
    ----------
    v_ref : float
        Preferred walking speed [m/s] (default 1.0, the paper's cruising speed).
    K_p : float
        Proportional gain [N s/m] (default 60); >= 0.
    K_i : float
        Integral gain [N/m] (default 30); >= 0.
    T_m : float
        Muscle time constant [s] (default 0.2); > 0.
    F_max : float
        Strongest push [N] (default 40); >= 0.
    F_start : float
        Initial push [N] (default 10); 0 <= F_start <= F_max.
    """

    v_ref: float = 1.0
    K_p: float = 60.0
    K_i: float = 30.0
    T_m: float = 0.2
    F_max: float = 40.0
    F_start: float = 10.0

    def validate(self) -> "SpeedUserParameters":
        """Raise :class:`~walkassist.errors.ParameterError` naming every bad value."""
        problems = value_problems(
            [("v_ref", self.v_ref, "finite")]
            + [(n, getattr(self, n), "nonnegative") for n in ("K_p", "K_i", "F_max")]
            + [("T_m", self.T_m, "positive")])
        if not (0.0 <= self.F_start <= self.F_max):
            problems.append(f"F_start = {self.F_start!r} must be in [0, F_max]")
        if problems:
            raise ParameterError("bad user parameters", problems=problems,
                                 variable=problems[0].split(" ")[0])
        return self


def force_command(q: float, v: float, p: SpeedUserParameters) -> tuple:
    """Command of the PI law before the muscle lag.

    Returns
    -------
    u, u_sat : float
        Raw and limited command [N], ``0 <= u_sat <= F_max``.
    """
    u = p.K_p * (p.v_ref - v) + p.K_i * q
    return u, (0.0 if u < 0.0 else (p.F_max if u > p.F_max else u))


def derivatives(state: tuple, v: float, p: SpeedUserParameters) -> tuple:
    """Time derivative of ``(q, F)`` at walker speed ``v`` [m/s]."""
    q, F = state
    e = p.v_ref - v
    u, u_sat = force_command(q, v, p)
    # Conditional integration: stop integrating while saturated in the direction of e.
    q_dot = 0.0 if (u > p.F_max and e > 0.0) or (u < 0.0 and e < 0.0) else e
    return (q_dot, (u_sat - F) / p.T_m)


def initial_state(p: SpeedUserParameters) -> tuple:
    """``(q, F)`` at start: F = F_start and q = F_start / K_i (0 if K_i = 0)."""
    return (p.F_start / p.K_i if p.K_i > 0.0 else 0.0, p.F_start)


def integrate(state: tuple, dt: float, v: float, p: SpeedUserParameters, *,
              max_substep: float = 2e-3) -> tuple:
    """Advance ``(q, F)`` by ``dt`` [s] with ``v`` held; RK4, ``ceil(dt / max_substep)``
    equal sub-steps. F is kept in [0, F_max] (a guard against round-off only)."""
    if dt <= 0.0:
        return tuple(state)
    n = max(1, math.ceil(dt / max_substep - 1e-9))
    h = dt / n
    q, F = state
    for _ in range(n):
        a = derivatives((q, F), v, p)
        b = derivatives((q + 0.5 * h * a[0], F + 0.5 * h * a[1]), v, p)
        c = derivatives((q + 0.5 * h * b[0], F + 0.5 * h * b[1]), v, p)
        d = derivatives((q + h * c[0], F + h * c[1]), v, p)
        q += h / 6.0 * (a[0] + 2.0 * (b[0] + c[0]) + d[0])
        F += h / 6.0 * (a[1] + 2.0 * (b[1] + c[1]) + d[1])
        F = 0.0 if F < 0.0 else (p.F_max if F > p.F_max else F)
    return (q, F)


def transfer_function(p: SpeedUserParameters) -> tuple:
    """Linear (unsaturated) law from the speed error E = v_ref - v to the push F.

    Returns
    -------
    num, den : tuple of float
        Polynomial coefficients in s, highest power first:
        F(s)/E(s) = (K_p s + K_i) / (T_m s^2 + s). From the walker's speed v the sign
        flips: F(s)/V(s) = -num/den.
    """
    return (p.K_p, p.K_i), (p.T_m, 1.0, 0.0)


def response_constant_error(t: float, q0: float, F0: float, e: float,
                            p: SpeedUserParameters) -> tuple:
    """Closed form of ``(q, F)`` after ``t`` [s] at a constant error ``e`` [m/s],
    valid while the command stays inside (0, F_max)."""
    u0 = p.K_p * e + p.K_i * q0
    ramp = p.K_i * e
    decay = math.exp(-t / p.T_m)
    F = u0 + ramp * (t - p.T_m) + (F0 - u0 + ramp * p.T_m) * decay
    return (q0 + e * t, F)
