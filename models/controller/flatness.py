"""Differential flatness of the walker on a slope (paper section III, eq. 17-21).

The flat outputs are the horizontal position of the centre of mass, y1 = x and
y2 = y. Every state and both wheel torques follow from y1, y2 and their first three
time derivatives, given the slope z(y) and the user force F (held constant over a plan).
The map is written without angles and without inverting eq. 16's matrix A (singular
when a wheel is at rest): with sigma = sqrt(1 + z'^2) and s the arc length of the
slope in the direction of y,

    s'   = y2' sigma
    s''  = y2'' sigma + z' z'' y2'^2 / sigma
    s''' = y2''' sigma + 3 z' z'' y2' y2'' / sigma
           + (z''^2 + z' z''') y2'^3 / sigma - z'^2 z''^2 y2'^3 / sigma^3
    v = sqrt(y1'^2 + s'^2),  cos(theta) = y1' / v,  sin(theta) = s' / v
    v' = (y1' y1'' + s' s'') / v
    omega  = (y1' s'' - y1'' s') / v^2
    omega' = (y1' s''' - y1''' s') / v^2 - 2 omega v' / v
    alpha' = z'' / (1 + z'^2) y2'

and from eq. 12 the torque sum and difference (``params.model`` PAPER)

    tau_r + tau_l = r (m v' - F + m g sin(theta) sin(alpha))
    tau_r - tau_l = (r / b) (I33 omega' + alpha'^2 cos sin (I11 - I22)
                             + alpha' sin(theta) omega I13),

or, with the corrected model (default, docs/plant.md), with alpha'' = (z''' y2'^2 +
z'' y2'') / (1 + z'^2) - 2 z' z''^2 y2'^2 / (1 + z'^2)^2 (eq. 17), kappa = alpha' / v,
J = I11 cos^2 + I22 sin^2 and dp/dt = J alpha'' + 2 (I22 - I11) sin cos omega alpha'
+ I13 (omega' cos - omega^2 sin),

    tau_r + tau_l = r (m v' + kappa dp/dt - F + m g sin(theta) sin(alpha))
    tau_r - tau_l = (r / b) (I33 omega' + I13 cos(theta) alpha'' + alpha'^2 cos sin (I11 - I22)).

The trajectory is parameterised in normalised time u = t / tf in [0, 1] (eq. 22-25
rescaled): a quintic that meets the boundary conditions plus ``n_modes`` mode functions
that vanish with their first two derivatives at both ends. All functions broadcast over
leading batch axes so a finite-difference Jacobian is one numpy evaluation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre as _leg
from numpy.polynomial import polynomial as _poly

from ..walker.dynamics import WalkerModel

__all__ = [
    "FlatBasis",
    "FlatTrajectory",
    "boundary_derivatives",
    "flat_to_state",
]


def _hermite_inverse() -> np.ndarray:
    """Monomial coefficients of the quintic from (P, P', P'') at u = 0 and u = 1."""
    rows = []
    for u0 in (0.0, 1.0):
        for d in range(3):
            row = np.zeros(6)
            for j in range(d, 6):
                row[j] = np.prod(np.arange(j - d + 1, j + 1)) * (u0 ** (j - d) if j > d else 1.0)
            rows.append(row)
    # rows ordered (P(0), P'(0), P''(0), P(1), P'(1), P''(1))
    return np.linalg.inv(np.array(rows))


def _mode_coefficients(n_modes: int) -> list:
    """Monomial coefficients of the mode functions 64 u^3 (1-u)^3 P_{i-1}(2u - 1).

    They span the same kind of space as eq. 25 (zero value, slope and curvature at
    both ends) and stay of order one on [0, 1] whatever tf is.
    """
    bump = 64.0 * _poly.polypow([0.0, 1.0, -1.0], 3)  # 64 u^3 (1 - u)^3
    modes = []
    for i in range(n_modes):
        c = np.zeros(i + 1)
        c[i] = 1.0
        leg_in_x = _leg.leg2poly(c)  # polynomial in x = 2u - 1
        in_u = np.zeros(1)
        for j, cj in enumerate(leg_in_x):
            in_u = _poly.polyadd(in_u, cj * _poly.polypow([-1.0, 2.0], j))
        modes.append(_poly.polymul(bump, in_u))
    return modes


class FlatBasis:
    """Basis matrices of the flat outputs on a grid of normalised times.

    Parameters
    ----------
    n_modes : int
        Number k of mode functions per flat output (eq. 22), k >= 0.

    Notes
    -----
    ``y(u) = bc @ H[d].T + coef @ M[d].T`` gives the d-th u-derivative of a flat output
    on the grid, with ``bc = (y(0), y'(0) tf, y''(0) tf^2, y(tf), y'(tf) tf, y''(tf) tf^2)``.
    """

    def __init__(self, n_modes: int) -> None:
        self.n_modes = int(n_modes)
        hinv = _hermite_inverse()  # column j: monomial coefficients of basis function j
        modes = _mode_coefficients(self.n_modes)
        degree = max([5] + [len(c) - 1 for c in modes])
        C = np.zeros((degree + 1, 6 + self.n_modes))
        C[:6, :6] = hinv
        for i, c in enumerate(modes):
            C[:len(c), 6 + i] = c
        # derivative coefficient matrices: d/du of sum c_j u^j
        self._coef = [C]
        for _ in range(3):
            prev = self._coef[-1]
            nxt = np.zeros_like(prev)
            nxt[:-1] = prev[1:] * np.arange(1, degree + 1)[:, None]
            self._coef.append(nxt)
        self._powers = np.arange(degree + 1)

    @property
    def powers(self) -> np.ndarray:
        """Powers 0..degree of u of the monomial coefficients (do not modify)."""
        return self._powers

    def coefficients(self, d: int) -> np.ndarray:
        """Monomial coefficients of the d-th u-derivative (d = 0..3) of every basis
        function, lowest power first: shape (degree + 1, 6 + n_modes), columns ordered
        as ``H`` then ``M`` of :meth:`matrices`. Do not modify (shared)."""
        return self._coef[d]

    def matrices(self, u) -> tuple:
        """Basis values and u-derivatives 0..3 at the normalised times ``u``.

        Parameters
        ----------
        u : ndarray, shape (n,)
            Normalised times in [0, 1].

        Returns
        -------
        H : ndarray, shape (4, n, 6)
            Quintic boundary basis, derivative order first.
        M : ndarray, shape (4, n, n_modes)
            Mode functions.
        """
        u = np.atleast_1d(np.asarray(u, dtype=float))
        V = u[:, None] ** self._powers
        out = np.stack([V @ c for c in self._coef])
        return out[:, :, :6], out[:, :, 6:]


@dataclass(frozen=True)
class FlatTrajectory:
    """States, torques and wheel speeds along a trajectory, from the flat map.

    Every attribute is an ndarray of the broadcast shape of the inputs
    (batch axes first, grid last).

    Attributes
    ----------
    x, y : positions [m]. theta_cos, theta_sin : cos and sin of the heading [-].
    v : heading speed [m/s]. v_dot : its rate [m/s^2].
    omega : turning rate [rad/s]. omega_dot : its rate [rad/s^2].
    alpha_sin : sin of the slope angle [-]. alpha_dot : slope angle rate [rad/s].
    tau_r, tau_l : wheel torques [N m]. w_r, w_l : wheel speeds [rad/s].
    """

    x: np.ndarray
    y: np.ndarray
    theta_cos: np.ndarray
    theta_sin: np.ndarray
    v: np.ndarray
    v_dot: np.ndarray
    omega: np.ndarray
    omega_dot: np.ndarray
    alpha_sin: np.ndarray
    alpha_dot: np.ndarray
    tau_r: np.ndarray
    tau_l: np.ndarray
    w_r: np.ndarray
    w_l: np.ndarray

    @property
    def theta(self) -> np.ndarray:
        """Heading in (-pi, pi] [rad] (unwrap along the last axis when needed)."""
        return np.arctan2(self.theta_sin, self.theta_cos)

    def gains(self, K_max: float) -> tuple:
        """Braking gains K = -tau / wheel speed [N m s/rad], clipped to |K| <= K_max.

        Where a wheel is (numerically) at rest the gain is 0: the plan's torque is
        bounded by ``K_max`` times the wheel speed there (see the planner), so the
        gain law cannot and need not produce torque.
        """
        out = []
        for tau, w in ((self.tau_r, self.w_r), (self.tau_l, self.w_l)):
            if isinstance(w, float) and isinstance(tau, float):  # scalars (numpy's too)
                K = -tau / w if abs(w) > 1e-9 else 0.0
                out.append(min(max(K, -K_max), K_max))
                continue
            safe = np.abs(w) > 1e-9
            K = np.where(safe, -tau / np.where(safe, w, 1.0), 0.0)
            out.append(np.clip(K, -K_max, K_max))
        return tuple(out)


def boundary_derivatives(x, y, cos_theta, sin_theta, v, omega, v_dot, dz, d2z) -> tuple:
    """Flat outputs and their first two time derivatives at a boundary (eq. 21).

    Parameters
    ----------
    x, y : float or ndarray
        Position [m].
    cos_theta, sin_theta : float or ndarray
        Heading as cosine and sine (no angle: regular at any heading).
    v, omega, v_dot : float or ndarray
        Speed [m/s], turning rate [rad/s], speed rate [m/s^2].
    dz, d2z : float or ndarray
        Slope z'(y) [-] and z''(y) [1/m] at ``y``.

    Returns
    -------
    (y1, y1_dot, y1_ddot), (y2, y2_dot, y2_ddot)
        Each entry broadcast to the common shape.
    """
    sigma = np.sqrt(1.0 + dz * dz)
    y1_dot = v * cos_theta
    s_dot = v * sin_theta
    y2_dot = s_dot / sigma
    y1_ddot = v_dot * cos_theta - v * sin_theta * omega
    s_ddot = v_dot * sin_theta + v * cos_theta * omega
    y2_ddot = (s_ddot - dz * d2z * y2_dot * y2_dot / sigma) / sigma
    return (x, y1_dot, y1_ddot), (y, y2_dot, y2_ddot)


def flat_to_state(Y1, Y2, slope, params, F) -> FlatTrajectory:
    """States and torques from the flat outputs and their time derivatives.

    Parameters
    ----------
    Y1, Y2 : sequence of 4 ndarray
        ``(y, y', y'', y''')`` of each flat output in physical time [m, m/s, m/s^2,
        m/s^3], all of one broadcastable shape.
    slope : Slope
        Ground profile with ``derivatives(y) -> (z, z', z'', z''')`` on arrays.
    params : WalkerParameters
        Walker parameters (the controller's copy).
    F : float or ndarray
        User force along the heading [N].

    Returns
    -------
    FlatTrajectory
        Of Python floats when ``Y1``, ``Y2`` and the slope's derivatives are floats
        (the per-step path of the controller: no numpy scalars); a zero speed then
        raises ZeroDivisionError where arrays give NaN.
    """
    p = params
    sqrt = math.sqrt if type(Y2[0]) is float else np.sqrt
    y1, y1d, y1dd, y1ddd = Y1
    y2, y2d, y2dd, y2ddd = Y2
    _, dz, d2z, d3z = slope.derivatives(y2)
    sec2 = 1.0 + dz * dz
    sigma = sqrt(sec2)
    inv_sigma = 1.0 / sigma
    zz = dz * d2z
    y2d2 = y2d * y2d
    s1 = y2d * sigma
    s2 = y2dd * sigma + zz * y2d2 * inv_sigma
    s3 = (y2ddd * sigma + 3.0 * zz * y2d * y2dd * inv_sigma
          + (d2z * d2z + dz * d3z) * y2d2 * y2d * inv_sigma
          - zz * zz * y2d2 * y2d * inv_sigma ** 3)
    v2 = y1d * y1d + s1 * s1
    v = sqrt(v2)
    inv_v = 1.0 / v
    c = y1d * inv_v
    s = s1 * inv_v
    v_dot = (y1d * y1dd + s1 * s2) * inv_v
    omega = (y1d * s2 - y1dd * s1) / v2
    omega_dot = (y1d * s3 - y1ddd * s1) / v2 - 2.0 * omega * v_dot * inv_v
    alpha_dot = d2z / sec2 * y2d
    sin_a = dz * inv_sigma
    if p.model is WalkerModel.PAPER:
        tau_sum = p.r * (p.m * v_dot - F + p.m * p.g * s * sin_a)
        tau_diff = (p.r / p.b) * (p.I33 * omega_dot
                                  + alpha_dot * alpha_dot * c * s * (p.I11 - p.I22)
                                  + alpha_dot * s * omega * p.I13)
    else:  # the Lagrange equations (docs/plant.md)
        alpha_ddot = ((d3z * y2d2 + d2z * y2dd) / sec2
                      - 2.0 * dz * d2z * d2z * y2d2 / (sec2 * sec2))
        kappa = d2z / sec2 * s * inv_sigma  # alpha' / v
        J = p.I11 * c * c + p.I22 * s * s
        p_dot = (J * alpha_ddot + 2.0 * (p.I22 - p.I11) * s * c * omega * alpha_dot
                 + p.I13 * (omega_dot * c - omega * omega * s))
        tau_sum = p.r * (p.m * v_dot + kappa * p_dot - F + p.m * p.g * s * sin_a)
        tau_diff = (p.r / p.b) * (p.I33 * omega_dot + p.I13 * c * alpha_ddot
                                  + alpha_dot * alpha_dot * c * s * (p.I11 - p.I22))
    tau_r = 0.5 * (tau_sum + tau_diff)
    tau_l = 0.5 * (tau_sum - tau_diff)
    bw = p.b * omega
    return FlatTrajectory(
        x=y1, y=y2, theta_cos=c, theta_sin=s, v=v, v_dot=v_dot, omega=omega,
        omega_dot=omega_dot, alpha_sin=sin_a, alpha_dot=alpha_dot,
        tau_r=tau_r, tau_l=tau_l, w_r=(v + bw) / p.r, w_l=(v - bw) / p.r,
    )
