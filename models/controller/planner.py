"""Flatness-based trajectory planner: the nonlinear programs of eq. 26-27.

A plan goes from a measured state to the goal state in time tf. Its decision
variables are the mode coefficients a and b of both flat outputs (eq. 22), the free
accelerations v-dot(0) and v-dot(tf), the duration tf and, in the mode with a free final
heading, the final heading. The constraints are imposed on a coarse grid of
``n_grid`` points (with a small safety margin) and the result is accepted only after
every constraint holds on a grid of ``n_check`` points: the optimiser's success flag
alone is never trusted.

Constraints, per grid point and wheel (all regular, no division by a wheel speed):

- torque limit ``|tau| <= tau_max``;
- gain limit ``|tau| <= K_max |wheel speed|`` (the gain law tau = -K w cannot make
  torque at a wheel at rest, so the plan must not ask for it);
- wheel speed floor ``w >= w_lo`` with ``w_lo = min(tau_max / K_max, w(0) / 2)``: both
  wheels keep rolling forward fast enough for the gain law to reach the torque limit
  (no pivot turns about a stopped wheel, where the gain would have to be infinite);
- passivity (passive modes only) ``tau * wheel speed <= 0``;
- speed floor ``v >= v_lo`` with ``v_lo = min(v_min, v(0) / 2)`` so that the measured
  start is always admitted, and (with a finite ``v_max``) the speed limit
  ``v <= max(v_max, v(0))``;
- heading within ``max_heading_error`` of the goal heading (relaxed to admit the start),
  and a duration of at most ``max_detour`` times the straight-line time plus 2 s: the
  planner does not send the user round a loop.

The objective is one of :class:`Objective`; the default holds the walking speed near the
goal speed with a small torque effort.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np
from scipy.optimize._slsqplib import slsqp as _slsqp_step  # SciPy >= 1.16

from ...errors import ParameterError, PlanningError, PlanningTimeout
from ..walker.dynamics import WalkerParameters
from .flatness import FlatBasis, FlatTrajectory, flat_to_state

__all__ = [
    "Budget",
    "Solve",
    "PlanMode",
    "Objective",
    "BoundaryState",
    "PlannerSettings",
    "Plan",
    "plan_trajectory",
]


class PlanMode(IntEnum):
    """Which nonlinear program to solve (codes as the controller's ``mode`` output)."""

    #: Eq. 27: non-negative gains (tau * wheel speed <= 0), torque limits, goal heading.
    PASSIVE = 0
    #: Eq. 27 with the final heading as a decision variable.
    PASSIVE_FREE_HEADING = 1
    #: Eq. 26: torque limits only.
    ACTIVE = 2


class Objective(IntEnum):
    """Objective J of the nonlinear programs."""

    #: Mean squared relative deviation of v from the goal speed, plus small effort.
    WALKING_SPEED = 0
    #: Duration tf [s] (scaled), plus small effort.
    MINIMUM_TIME = 1
    #: Energy the motors put into the wheels [J] (scaled), plus a small speed term.
    MINIMUM_ACTIVE_ENERGY = 2


class Budget:
    """The work one re-planning cascade may do, shared by its solves.

    Parameters
    ----------
    evaluations : int
        Evaluations of the nonlinear program (objective and constraints at a point, or
        their finite-difference Jacobian: one batched evaluation of the flat map each,
        with the optimiser's step) [-], 0 for no limit. One on a grid k times as fine
        as ``n_grid`` (the refinements) counts k^2 times: the optimiser's step grows
        faster than the number of constraints. Deterministic: the same run gives the same plans on any
        machine.
    cpu_time : float
        CPU time of the calling thread [s] (:func:`time.thread_time`) from the
        construction of the budget, 0 for no limit. Bounds the latency on the machine
        at hand, at the price of reproducibility when it runs out.
    """

    def __init__(self, *, evaluations: int = 0, cpu_time: float = 0.0) -> None:
        self.evaluations = int(evaluations)
        self.used = 0
        self._deadline = _time.thread_time() + cpu_time if cpu_time > 0.0 else None

    def charge(self, weight: float = 1.0) -> bool:
        """Ask for an evaluation of ``weight`` evaluations on the optimiser's grid (more
        on a finer grid): False and counted when it fits, True (not counted) when the
        budget is exhausted (do not evaluate)."""
        if self.evaluations and self.used + weight > self.evaluations:
            return True
        if self._deadline is not None and _time.thread_time() > self._deadline:
            return True
        self.used += weight
        return False

    @property
    def exhausted(self) -> bool:
        """No evaluation left."""
        return ((self.evaluations > 0 and self.used >= self.evaluations)
                or (self._deadline is not None and _time.thread_time() > self._deadline))


@dataclass(frozen=True)
class BoundaryState:
    """A state at a plan's end.

    Parameters
    ----------
    x, y : float
        Position [m].
    theta : float
        Heading [rad].
    v : float
        Heading speed [m/s], > 0.
    omega : float
        Turning rate [rad/s].
    """

    x: float
    y: float
    theta: float
    v: float
    omega: float = 0.0


@dataclass(frozen=True)
class PlannerSettings:
    """Numerical settings of the planner.

    Parameters
    ----------
    n_modes : int
        Mode functions per flat output (eq. 22), default 3.
    n_grid : int
        Points of the optimiser's constraint grid, default 20.
    n_check : int
        Points of the verification grid, default 200.
    K_max : float
        Gain limit |K| [N m s/rad], default 2.
    v_min : float
        Speed floor [m/s], default 0.3 (relaxed to half the start speed if lower).
    v_max : float
        Speed limit [m/s] of the plans (relaxed to the start speed if higher); default
        inf (none). The controller passes its speed limit.
    speed_band : float
        Hard band [m/s] of the planned speed about the goal speed, |v - v_goal| <= band
        (the paper's "constant walking speed" in both modes; relaxed to admit the start
        speed); default inf (none).
    margin : float
        Safety margin of the scaled constraints on the optimiser's grid, default 1e-3.
    max_iter : int
        SLSQP iteration limit with a warm start, default 40.
    max_iter_cold : int
        SLSQP iteration limit without one (first plan, after a fallback), default 100.
    max_evaluations : int
        Limit of objective/constraint evaluations (line-search steps included), 0 for
        none (default).
    ftol : float
        SLSQP tolerance on the objective relative to its value where the solve started
        (the programme is scaled, :class:`_SlsqpRun`), and on the scaled constraints'
        violation, default 1e-6.
    ftol_cold : float
        The same for a solve without a warm start, default 1e-3 (the warm solves that
        follow converge its plan). A solve that converges at an objective below a
        quarter of the one it started from is run once more from there (at most twice),
        scaled where it is.
    settle_tol : float
        A real-time iterate (:meth:`Solve.advance` with ``iterations``) becomes the plan
        only when its iteration changed the objective by at most this fraction of it,
        default 0.01; else the solve goes on an iteration at a time (the warm start was
        far from the new optimum).
    effort_weight : float
        Weight of the scaled torque effort in the objective, default 0.01.
    objective : Objective
        Default :attr:`Objective.WALKING_SPEED`.
    tf_min, tf_max : float
        Bounds of the plan duration [s], default 0.2 and 120.
    max_detour : float
        A plan may last at most ``max_detour`` times the straight-line time
        (distance / goal speed) plus 2 s; default 3. Goals that need a longer detour
        (a loop) count as unreachable.
    max_heading_error : float
        The plan's heading stays within this angle of the goal heading [rad] (relaxed to
        admit the start); default 3 pi / 4. Together with ``max_detour`` this makes a
        goal behind the walker at its own heading unreachable instead of planning a loop.
    """

    n_modes: int = 3
    n_grid: int = 20
    n_check: int = 200
    K_max: float = 2.0
    v_min: float = 0.3
    v_max: float = math.inf
    speed_band: float = math.inf
    margin: float = 1e-3
    max_iter: int = 40
    max_iter_cold: int = 100
    max_evaluations: int = 0
    ftol: float = 1e-6
    ftol_cold: float = 1e-3
    settle_tol: float = 0.01
    effort_weight: float = 0.01
    objective: Objective = Objective.WALKING_SPEED
    tf_min: float = 0.2
    tf_max: float = 120.0
    max_detour: float = 3.0
    max_heading_error: float = 3.0 * math.pi / 4.0

    def validate(self) -> "PlannerSettings":
        """Raise :class:`~walkassist.errors.ParameterError` naming every bad value."""
        problems = []
        if not (isinstance(self.n_modes, int) and 0 <= self.n_modes <= 12):
            problems.append(f"n_modes = {self.n_modes!r} must be an integer in 0..12")
        if not (isinstance(self.n_grid, int) and 6 <= self.n_grid <= 400):
            problems.append(f"n_grid = {self.n_grid!r} must be an integer in 6..400")
        if not (isinstance(self.n_check, int) and self.n_check >= 2 * max(self.n_grid, 6)):
            problems.append(f"n_check = {self.n_check!r} must be >= 2 n_grid")
        for name in ("K_max", "v_min", "tf_min", "ftol", "ftol_cold", "settle_tol"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                problems.append(f"{name} = {value!r} must be finite and > 0")
        if not (self.speed_band > 0.0):
            problems.append(f"speed_band = {self.speed_band!r} must be > 0 (inf: none)")
        if not (self.v_max > self.v_min):
            problems.append(f"v_max = {self.v_max!r} must exceed v_min = {self.v_min!r}")
        for name in ("margin", "effort_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                problems.append(f"{name} = {value!r} must be finite and >= 0")
        if not (math.isfinite(self.max_detour) and self.max_detour >= 1.0):
            problems.append(f"max_detour = {self.max_detour!r} must be finite and >= 1")
        if not (0.0 < self.max_heading_error <= math.pi):
            problems.append(f"max_heading_error = {self.max_heading_error!r} must be in (0, pi]")
        if not (self.tf_max > self.tf_min):
            problems.append(f"tf_max = {self.tf_max!r} must exceed tf_min")
        if not (isinstance(self.max_evaluations, int) and self.max_evaluations >= 0):
            problems.append(f"max_evaluations = {self.max_evaluations!r} must be an integer >= 0")
        for name in ("max_iter", "max_iter_cold"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                problems.append(f"{name} = {value!r} must be an integer >= 1")
        try:
            Objective(self.objective)
        except ValueError:
            problems.append(f"objective = {self.objective!r} is not one of "
                            f"{[o.value for o in Objective]}")
        if problems:
            raise ParameterError("bad planner settings", problems=problems,
                                 variable=problems[0].split(" ")[0])
        return self


_BASIS_CACHE: dict = {}
_FLAT_BASIS: dict = {}


def _basis(n_modes: int) -> FlatBasis:
    hit = _FLAT_BASIS.get(n_modes)
    if hit is None:
        hit = _FLAT_BASIS[n_modes] = FlatBasis(n_modes)
    return hit


def _grid(n_modes: int, n: int) -> tuple:
    """(u, weights, H stacked (6, 4n), M stacked (k, 4n)) for n equally spaced points."""
    key = (n_modes, n)
    hit = _BASIS_CACHE.get(key)
    if hit is None:
        u = np.linspace(0.0, 1.0, n)
        w = np.full(n, 1.0 / (n - 1))
        w[0] = w[-1] = 0.5 / (n - 1)
        H, M = _basis(n_modes).matrices(u)
        Hs = np.ascontiguousarray(H.transpose(2, 0, 1).reshape(6, 4 * n))
        Ms = np.ascontiguousarray(M.transpose(2, 0, 1).reshape(n_modes, 4 * n))
        hit = (u, w, Hs, Ms)
        _BASIS_CACHE[key] = hit
    return hit


def _unit_grid(n: int) -> np.ndarray:
    """n equally spaced points on [0, 1] (cached; do not modify)."""
    hit = _UNIT_GRIDS.get(n)
    if hit is None:
        hit = _UNIT_GRIDS[n] = np.linspace(0.0, 1.0, n)
    return hit


_UNIT_GRIDS: dict = {}


def _flat_boundary(x, y, v, v_dot, cos_t, sin_t, omega, dz, d2z, tf, tf2) -> tuple:
    """Flat outputs and their first two derivatives at one end of a plan (eq. 21).

    Derivatives are with respect to normalised time u = t / tf (so scaled by tf and
    tf^2). Any argument may be an array of the batch shape.

    Returns
    -------
    (y1, y1', y1''), (y2, y2', y2'') : tuple of two tuples
    """
    sigma = math.sqrt(1.0 + dz * dz)
    y_dot = v * sin_t / sigma
    return ((x, v * cos_t * tf, (v_dot * cos_t - v * sin_t * omega) * tf2),
            (y, y_dot * tf,
             ((v_dot * sin_t + v * cos_t * omega - dz * d2z * y_dot * y_dot / sigma) / sigma)
             * tf2))


class _ComplexStepSlope:
    """A slope that also takes complex positions y + i e (e of the order of a complex
    step): z(y + i e) = z(y) + i e dz/dy(y) to first order, and so for the first three
    derivatives (with :meth:`Slope.fourth_derivative`), which is all a complex-step
    derivative needs (the slopes themselves work on real arrays)."""

    def __init__(self, slope) -> None:
        self.slope = slope

    def derivatives(self, y):
        if not np.iscomplexobj(y):
            return self.slope.derivatives(y)
        yr, e = y.real, y.imag
        z, dz, d2z, d3z = self.slope.derivatives(yr)
        d4z = self.slope.fourth_derivative(yr)
        return (z + 1j * e * dz, dz + 1j * e * d2z, d2z + 1j * e * d3z, d3z + 1j * e * d4z)


def _cmin(a, b):
    """np.minimum that keeps a complex step's derivative (compares real parts)."""
    if np.iscomplexobj(a) or np.iscomplexobj(b):
        return np.where(np.real(a) <= np.real(b), a, b)
    return np.minimum(a, b)


def _cabs(a):
    """np.abs that keeps a complex step's derivative."""
    if np.iscomplexobj(a):
        return a * np.sign(a.real)
    return np.abs(a)


class _Problem:
    """One nonlinear program: boundary data, grids, batched evaluation.

    Every evaluation broadcasts over a batch of decision vectors, real or complex: a
    complex batch x + i h d gives the directional derivative along d of every value as
    its imaginary part over h, exact to rounding (the complex-step derivative: the flat
    map is analytic, and its two kinks, min and abs, compare real parts).
    """

    def __init__(self, start, goal, F, slope, params, mode, settings) -> None:
        self.start = start
        self.goal = goal
        self.F = float(F)
        self.slope = slope
        self._cs_slope = _ComplexStepSlope(slope)
        self.params = params
        self.mode = PlanMode(mode)
        self.settings = settings
        k = settings.n_modes
        self.k = k
        self.n_var = 2 * k + 3 + (1 if self.mode == PlanMode.PASSIVE_FREE_HEADING else 0)
        _, dz0, d2z0, _ = slope.derivatives(float(start.y))
        _, dzf, d2zf, _ = slope.derivatives(float(goal.y))
        self._s0 = (start.x, start.y, math.cos(start.theta), math.sin(start.theta),
                    start.v, start.omega, float(dz0), float(d2z0))
        self._sf = (goal.x, goal.y, goal.v, goal.omega, float(dzf), float(d2zf))
        self.v_ref = max(goal.v, 1e-3)
        self.w_ref = self.v_ref / params.r
        self.v_lo = min(settings.v_min, 0.5 * start.v)
        self.v_hi = max(settings.v_max, start.v)
        # the hard speed band, wide enough for the start
        self.band = max(settings.speed_band, abs(start.v - goal.v) + 0.01)
        # wheels keep rolling forward fast enough for the gain law to make tau_max
        # (K_max w >= tau_max), relaxed to admit the measured start
        w0 = min(start.v + params.b * start.omega, start.v - params.b * start.omega) / params.r
        self.w_lo = min(params.tau_max / settings.K_max, 0.5 * w0)
        self.tau_max = params.tau_max
        chord = math.hypot(goal.x - start.x, goal.y - start.y)
        self.tf_hi = min(settings.tf_max, settings.max_detour * chord / self.v_ref + 2.0)
        self.tf_hi = max(self.tf_hi, 1.5 * settings.tf_min)
        self.cg, self.sg = math.cos(goal.theta), math.sin(goal.theta)
        c_start = math.cos(start.theta - goal.theta)
        self.heading_lo = min(math.cos(settings.max_heading_error), c_start - 0.05)

    # -- decision vector ------------------------------------------------------------
    def split(self, P):
        k = self.k
        a = P[:, :k]
        b = P[:, k:2 * k]
        vd0 = P[:, 2 * k]
        vdf = P[:, 2 * k + 1]
        tf = P[:, 2 * k + 2]
        if self.mode == PlanMode.PASSIVE_FREE_HEADING:
            thf = P[:, 2 * k + 3]
        else:
            thf = np.full_like(tf, self.goal.theta)
        return a, b, vd0, vdf, tf, thf

    def boundary_vectors(self, P):
        """Quintic boundary vectors (B, 6) of both flat outputs, and a, b, tf."""
        a, b, vd0, vdf, tf, thf = self.split(P)
        x0, y0, c0, s0, v0, w0, dz0, d2z0 = self._s0
        xf, yf, vf, wf, dzf, d2zf = self._sf
        B = P.shape[0]
        tf2 = tf * tf
        bc = np.empty((2, B, 6), dtype=P.dtype)
        # goal: v-dot(tf) and, with a free heading, theta(tf) vary; start: only v-dot(0)
        if self.mode == PlanMode.PASSIVE_FREE_HEADING:
            cf, sf = np.cos(thf), np.sin(thf)
        else:
            cf, sf = self.cg, self.sg
        for col, end in ((0, (x0, y0, v0, vd0, c0, s0, w0, dz0, d2z0)),
                         (3, (xf, yf, vf, vdf, cf, sf, wf, dzf, d2zf))):
            for flat, values in enumerate(_flat_boundary(*end, tf, tf2)):
                for i, value in enumerate(values):  # scalars or (B,) arrays
                    bc[flat, :, col + i] = value
        return bc[0], bc[1], a, b, tf

    def trajectory(self, P, n: int) -> FlatTrajectory:
        """The flat map on an n-point grid for a batch P (B, n_var)."""
        _, _, Hs, Ms = _grid(self.k, n)
        bc1, bc2, a, b, tf = self.boundary_vectors(P)
        B = P.shape[0]
        Y = np.concatenate([bc1, bc2]) @ Hs
        if self.k:
            Y += np.concatenate([a, b]) @ Ms
        Y = Y.reshape(2, B, 4, n)
        inv = 1.0 / tf
        scale = np.empty((B, 4, 1), dtype=P.dtype)
        scale[:, 0, 0] = 1.0
        scale[:, 1, 0] = inv
        scale[:, 2, 0] = inv * inv
        scale[:, 3, 0] = inv * inv * inv
        Y = Y * scale
        slope = self._cs_slope if np.iscomplexobj(P) else self.slope
        return flat_to_state(Y[0].transpose(1, 0, 2), Y[1].transpose(1, 0, 2),
                             slope, self.params, self.F)

    # -- objective and constraints --------------------------------------------------
    def objective(self, tr: FlatTrajectory, P):
        s = self.settings
        _, w, _, _ = _grid(self.k, tr.v.shape[-1])
        tau_n2 = (tr.tau_r ** 2 + tr.tau_l ** 2) / (self.tau_max ** 2)
        effort = tau_n2 @ w
        speed = (((tr.v - self.goal.v) / self.v_ref) ** 2) @ w
        tf = P[:, 2 * self.k + 2]
        if s.objective == Objective.MINIMUM_TIME:
            J = tf / 10.0 + s.effort_weight * effort
        elif s.objective == Objective.MINIMUM_ACTIVE_ENERGY:
            p_in = -_cmin(-tr.tau_r * tr.w_r, 0.0) - _cmin(-tr.tau_l * tr.w_l, 0.0)
            J = tf * (p_in @ w) / (self.tau_max * self.w_ref) + 0.1 * speed + s.effort_weight * effort
        else:
            J = speed + s.effort_weight * effort
        if self.k:
            J = J + 1e-4 * np.sum(P[:, :2 * self.k] ** 2, axis=1)
        if self.mode == PlanMode.PASSIVE_FREE_HEADING:
            # miss the goal heading as little as the passivity allows
            J = J + 0.1 * (1.0 - np.cos(P[:, -1] - self.goal.theta))
        return J

    def residuals(self, tr: FlatTrajectory, P):
        """Residuals r (B, n_r) of the sum-of-squares part of the objective, whose
        Gauss-Newton matrix 2 J_r^T J_r scales the optimiser's variables (for the
        default objective J = |r|^2 exactly; the others add terms that are not squares:
        the duration, the positive motor power)."""
        s = self.settings
        _, w, _, _ = _grid(self.k, tr.v.shape[-1])
        sw = np.sqrt(w)
        speed = {Objective.WALKING_SPEED: 1.0, Objective.MINIMUM_TIME: 0.0,
                 Objective.MINIMUM_ACTIVE_ENERGY: 0.1}[Objective(s.objective)]
        ew = math.sqrt(s.effort_weight) / self.tau_max
        parts = [(math.sqrt(speed) / self.v_ref) * (tr.v - self.goal.v) * sw,
                 ew * tr.tau_r * sw, ew * tr.tau_l * sw, 1e-2 * P[:, :2 * self.k]]
        if self.mode == PlanMode.PASSIVE_FREE_HEADING:
            parts.append(math.sqrt(0.2) * np.sin(0.5 * (P[:, -1:] - self.goal.theta)))
        return np.concatenate(parts, axis=-1)

    def constraints(self, tr: FlatTrajectory, margin: float):
        """Scaled inequality constraints (>= 0 when met), shape (B, m)."""
        tm2 = self.tau_max ** 2
        K2 = self.settings.K_max ** 2 / tm2
        parts = []
        for tau, wh in ((tr.tau_r, tr.w_r), (tr.tau_l, tr.w_l)):
            # |tau| <= min(tau_max, K_max |w|) in one constraint
            parts.append(_cmin(1.0, K2 * wh * wh) - tau * tau / tm2)
            if self.mode != PlanMode.ACTIVE:
                parts.append(-tau * wh / (self.tau_max * self.w_ref))
            parts.append((wh - self.w_lo) / self.w_ref)
        parts.append((tr.v - self.v_lo) / self.v_ref)
        if math.isfinite(self.v_hi):
            parts.append((self.v_hi - tr.v) / self.v_ref)
        if math.isfinite(self.band):
            parts.append((self.band - _cabs(tr.v - self.goal.v)) / self.v_ref)
        parts.append(tr.theta_cos * self.cg + tr.theta_sin * self.sg - self.heading_lo)
        return np.concatenate(parts, axis=-1) - margin


@dataclass
class Plan:
    """A planned trajectory, feasible on the verification grid.

    Attributes
    ----------
    mode : PlanMode
    tf : float
        Duration [s]; the plan's own time runs over [0, tf].
    cost : float
        Objective value.
    iterations : int
        SLSQP iterations.
    margin : float
        Smallest scaled constraint value on the verification grid (>= 0) [-].
    solve_time : float
        Wall-clock time of the solve [s].
    theta_final : float
        Final heading [rad] (the goal's, or the free one).
    decision : ndarray, shape (n_var,)
        The decision vector (a, b, v-dot(0), v-dot(tf), tf[, theta(tf)]).
    settled : bool
        SLSQP converged, or the plan is the iterate of a real-time iteration
        (:meth:`Solve.advance` with ``iterations``) warm-started from a settled plan.
    """

    mode: PlanMode
    tf: float
    cost: float
    iterations: int
    margin: float
    solve_time: float
    theta_final: float
    decision: np.ndarray
    _problem: _Problem
    #: SLSQP converged, or the plan is the iterate of a real-time iteration warm-started
    #: from a settled plan (so near an optimum: the next re-plan may be one too).
    settled: bool = True
    #: Points of the optimiser's grid the plan was solved on (n_grid, or finer after a
    #: refinement) and the margin of its constraints there: with ``_problem`` the
    #: programme the plan solves (to solve it again, ``bench/planner.py``).
    grid: int = 0
    grid_margin: float = 0.0
    #: (Horner coefficients, preview matrix), made on first use by :meth:`_polynomials`.
    _poly: tuple | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def start(self) -> BoundaryState:
        """The state the plan starts from (measured, or predicted for a latency)."""
        return self._problem.start

    @property
    def goal(self) -> BoundaryState:
        """The goal state (with the goal heading even when the final heading was free)."""
        return self._problem.goal

    @property
    def F(self) -> float:
        """The user force the plan assumes [N]."""
        return self._problem.F

    def sample(self, t) -> FlatTrajectory:
        """The plan at its own times ``t`` [s] (clipped to [0, tf]).

        Parameters
        ----------
        t : float or ndarray, shape (n,)
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        u = np.clip(t / self.tf, 0.0, 1.0)
        pr = self._problem
        H, M = _basis(pr.k).matrices(u)
        bc1, bc2, a, b, tf = pr.boundary_vectors(self.decision[None, :])
        inv = 1.0 / self.tf
        Y1, Y2 = [], []
        for d in range(4):
            f = inv ** d
            Y1.append(((H[d] @ bc1[0]) + (M[d] @ a[0] if pr.k else 0.0)) * f)
            Y2.append(((H[d] @ bc2[0]) + (M[d] @ b[0] if pr.k else 0.0)) * f)
        return flat_to_state(tuple(Y1), tuple(Y2), pr.slope, pr.params, pr.F)

    def gains(self, t) -> tuple:
        """Planned gains (K_r, K_l) [N m s/rad] at the plan's times ``t`` [s]."""
        return self.sample(t).gains(self._problem.settings.K_max)

    def gains_at(self, t: float) -> tuple:
        """Planned gains (K_r, K_l) [N m s/rad] at one plan time ``t`` [s], as floats.

        The controller's per-step path: the values of :meth:`gains` (the same flat map
        and clipping; the flat outputs from their monomial coefficients by Horner's
        rule instead of the basis matrices, which differs by rounding only, below 1e-12
        N m s/rad) at a few microseconds instead of many numpy calls. NaN where the
        planned speed is zero (as :meth:`gains` gives).
        """
        try:
            tr = self._state_at(t)
        except ZeroDivisionError:
            return math.nan, math.nan
        K_r, K_l = tr.gains(self._problem.settings.K_max)
        return float(K_r), float(K_l)  # numpy scalars where the slope has them

    def _state_at(self, t: float) -> FlatTrajectory:
        """The plan at one plan time ``t`` [s] (clipped to [0, tf]) as floats, by Horner's
        rule (:meth:`gains_at`); ZeroDivisionError where the planned speed is zero."""
        horner, _ = self._polynomials()
        u = float(t) / self.tf
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)  # as np.clip, NaN kept
        Y = []
        for c in horner:
            acc = 0.0
            for cj in c:
                acc = acc * u + cj
            Y.append(acc)
        pr = self._problem
        return flat_to_state(Y[:4], Y[4:], pr.slope, pr.params, pr.F)

    def preview(self, t: float, n: int) -> tuple:
        """Positions and headings at ``n`` plan times equally spaced from ``t`` to ``tf``.

        Parameters
        ----------
        t : float
            Plan time [s] of the first point (clipped to [0, tf]).
        n : int
            Number of points, >= 2.

        Returns
        -------
        x, y, theta : ndarray, shape (n,)
            Position [m] and heading in (-pi, pi] [rad] (``sample(...).x, .y, .theta``
            up to rounding, from the flat outputs and their first derivatives only).
        """
        _, P = self._polynomials()
        u0 = min(max(t / self.tf, 0.0), 1.0)
        u = u0 + (1.0 - u0) * _unit_grid(n)
        Y = (u[:, None] ** _basis(self._problem.k).powers) @ P
        y2, y2d = Y[:, 1], Y[:, 3]
        _, dz, _, _ = self._problem.slope.derivatives(y2)
        s1 = y2d * np.sqrt(1.0 + dz * dz)
        return Y[:, 0], y2, np.arctan2(s1, Y[:, 2])

    def _polynomials(self) -> tuple:
        """Per plan, once: monomial coefficients in u of the flat outputs' time
        derivatives 0..3 (y1 then y2; each a tuple of floats, highest power first) and
        the matrix (degree + 1, 4) giving (y1, y2, y1', y2') from powers of u."""
        if self._poly is None:
            pr = self._problem
            basis = _basis(pr.k)
            bc1, bc2, a, b, _ = pr.boundary_vectors(self.decision[None, :])
            inv = 1.0 / self.tf
            cols = {}
            for j, w in enumerate((np.concatenate([bc1[0], a[0]]),
                                   np.concatenate([bc2[0], b[0]]))):
                for d in range(4):
                    cols[j, d] = (basis.coefficients(d) @ w) * inv ** d
            horner = tuple(tuple(cols[j, d][::-1].tolist()) for j in (0, 1) for d in range(4))
            P = np.stack([cols[0, 0], cols[1, 0], cols[0, 1], cols[1, 1]], axis=1)
            self._poly = (horner, P)
        return self._poly

    def check(self, n: int | None = None) -> float:
        """Smallest scaled constraint on an ``n``-point grid (default ``n_check``)."""
        return _verify(self._problem, self.decision, n)

    def _warm_start(self, elapsed: float, problem: "_Problem") -> np.ndarray:
        """Initial guess for ``problem`` from this plan shifted by ``elapsed`` [s].

        The remainder of this plan is sampled and its deviation from the new problem's
        boundary quintic is fitted by least squares with the mode functions. When the
        new problem aims elsewhere (a receding horizon's target moved on with the
        walker), the plan's shape is kept instead: the same mode coefficients in
        normalised time and the same duration, with v-dot(0) from this plan at
        ``elapsed``.
        """
        s = problem.settings
        old = self.decision
        pk = self._problem.k
        if problem.goal != self._problem.goal and pk == problem.k:
            P = np.zeros(problem.n_var)
            P[:2 * pk] = old[:2 * pk]
            P[2 * pk] = float(self._state_at(elapsed).v_dot)
            P[2 * pk + 1] = old[2 * pk + 1]
            P[2 * pk + 2] = min(max(self.tf, s.tf_min * 1.01), problem.tf_hi * 0.99)
            if problem.mode == PlanMode.PASSIVE_FREE_HEADING:
                P[-1] = self.theta_final
            return P
        tf_new = min(max(self.tf - elapsed, s.tf_min * 1.01), problem.tf_hi * 0.99)
        n = s.n_grid
        # positions of the remainder from the plan's polynomials (as sample() up to
        # rounding), v-dot at its start from the scalar path
        _, poly = self._polynomials()
        u_old = np.clip((elapsed + _unit_grid(n) * tf_new) / self.tf, 0.0, 1.0)
        ref = (u_old[:, None] ** _basis(pk).powers) @ poly[:, :2]
        vd0 = float(self._state_at(elapsed).v_dot)
        vdf = float(old[2 * pk + 1])
        P = np.zeros((1, problem.n_var))
        P[0, 2 * problem.k:2 * problem.k + 3] = (vd0, vdf, tf_new)
        if problem.mode == PlanMode.PASSIVE_FREE_HEADING:
            P[0, -1] = self.theta_final
        if problem.k:
            _, _, Hs, Ms = _grid(problem.k, n)
            bc1, bc2, _, _, _ = problem.boundary_vectors(P)
            base1 = (bc1 @ Hs[:, :n])[0]
            base2 = (bc2 @ Hs[:, :n])[0]
            M0 = Ms[:, :n].T
            sol, *_ = np.linalg.lstsq(M0, np.stack([ref[:, 0] - base1, ref[:, 1] - base2],
                                                   axis=1), rcond=None)
            P[0, :problem.k] = sol[:, 0]
            P[0, problem.k:2 * problem.k] = sol[:, 1]
        return P[0]


def _cold_start(problem: _Problem) -> np.ndarray:
    st, gl = problem.start, problem.goal
    dist = math.hypot(gl.x - st.x, gl.y - st.y)
    # a path that must turn is longer than the chord; heading change lengthens it
    turn = abs(math.cos(st.theta) * (gl.x - st.x) + math.sin(st.theta) * (gl.y - st.y))
    length = dist * (1.0 + 0.3 * (1.0 - turn / max(dist, 1e-9)))
    v_avg = 0.5 * (st.v + gl.v)
    s = problem.settings
    tf = min(max(length / max(v_avg, 0.1), s.tf_min * 1.5), problem.tf_hi * 0.95)
    P = np.zeros(problem.n_var)
    P[2 * problem.k + 2] = tf
    if problem.mode == PlanMode.PASSIVE_FREE_HEADING:
        P[-1] = gl.theta
    return P


def plan_trajectory(start: BoundaryState, goal: BoundaryState, *, F: float, slope,
                    params: WalkerParameters, mode: PlanMode = PlanMode.PASSIVE,
                    settings: PlannerSettings = PlannerSettings(),
                    warm_start: tuple | None = None, refine: bool = True,
                    initial_guess: np.ndarray | None = None,
                    budget: Budget | None = None, iterations: int | None = None) -> Plan:
    """Solve one nonlinear program (eq. 26 or 27) from ``start`` to ``goal``.

    Parameters
    ----------
    start, goal : BoundaryState
        Measured state and goal state. ``start.v`` must be > 0.05 m/s, ``goal.v`` > 0.
    F : float
        User force along the heading, held constant over the plan [N].
    slope : Slope
        Ground profile for the plan (the MPC passes the cubic fit of eq. 28-29).
    params : WalkerParameters
        The controller's copy of the walker parameters.
    mode : PlanMode
        Which program; default passive.
    settings : PlannerSettings
    warm_start : (Plan, float), optional
        A previous plan and the time elapsed since its start [s]; its remainder seeds the
        optimiser.
    refine : bool
        When the solution violates a constraint on the verification grid, solve again on
        a grid twice as fine with the constraints tightened by the violation, at most
        twice (default).
    initial_guess : ndarray, shape (n_var,), optional
        A decision vector to start from instead of ``warm_start``, with the iteration
        limit of a cold start.
    budget : Budget, optional
        The work the solve may do (charged at every evaluation); shared by the solves
        of one re-planning cascade.
    iterations : int, optional
        SLSQP iterations this call may do (a real-time iteration; default: no limit
        but the solver's own). When they are done before convergence, the iterate
        reached is the plan if it passes the verification.

    Returns
    -------
    Plan
        A plan whose constraints hold on the verification grid.

    Raises
    ------
    PlanningError
        No feasible plan was found; the message says why.
    PlanningTimeout
        The budget or ``iterations`` ran out first; ``.decision`` holds the last
        iterate and ``.solve`` the :class:`Solve`, which :meth:`Solve.advance`
        continues exactly where it stopped.
    """
    return Solve(start, goal, F=F, slope=slope, params=params, mode=mode, settings=settings,
                 warm_start=warm_start, refine=refine,
                 initial_guess=initial_guess).advance(budget=budget, iterations=iterations)


class Solve:
    """One nonlinear program being solved: SLSQP, then the verification and up to two
    refinements, resumable wherever a budget stopped it.

    The arguments are those of :func:`plan_trajectory`. :meth:`advance` does the work;
    a solve that ran out of budget keeps SLSQP's whole state (iterate, quasi-Newton
    matrix, line search) and continues with the next :meth:`advance` exactly as if it
    had not stopped: the same problem (the start it was given), the same iterates.

    Attributes
    ----------
    mode : PlanMode
    warm : bool
        Started from a previous plan (not cold, not from an initial guess).
    iterations : int
        SLSQP iterations so far (all grids).
    evaluations : float
        Evaluations so far, weighted as :meth:`Budget.charge` (all grids).
    parent_settled : bool
        Warm-started from a settled plan (:attr:`Plan.settled`): the supervisor gives
        such a solve a real-time iteration.
    solve_time : float
        Wall time of the advances so far [s].
    """

    def __init__(self, start: BoundaryState, goal: BoundaryState, *, F: float, slope,
                 params: WalkerParameters, mode: PlanMode = PlanMode.PASSIVE,
                 settings: PlannerSettings = PlannerSettings(),
                 warm_start: tuple | None = None, refine: bool = True,
                 initial_guess: np.ndarray | None = None) -> None:
        settings.validate()
        vals = (start.x, start.y, start.theta, start.v, start.omega, goal.x, goal.y,
                goal.theta, goal.v, goal.omega, F)
        if not all(math.isfinite(v) for v in vals):
            raise PlanningError("non-finite start, goal or force")
        if start.v < 0.05:
            raise PlanningError(f"start speed {start.v:.3g} m/s too low to plan "
                                "(heading undefined)")
        if goal.v <= 0.0:
            raise PlanningError("goal speed must be > 0")
        problem = _Problem(start, goal, F, slope, params, mode, settings)
        x0 = None
        if initial_guess is not None:
            guess = np.asarray(initial_guess, dtype=float)
            if guess.shape == (problem.n_var,) and np.all(np.isfinite(guess)):
                x0 = guess.copy()
        if x0 is None and warm_start is not None:
            prev, elapsed = warm_start
            try:
                x0 = prev._warm_start(elapsed, problem)
            except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
                x0 = None
            if x0 is not None and not np.all(np.isfinite(x0)):
                x0 = None
        self.warm = x0 is not None and initial_guess is None
        self.parent_settled = self.warm and warm_start[0].settled
        if x0 is None:
            x0 = _cold_start(problem)
        self.mode = problem.mode
        self.iterations = 0
        self.evaluations = 0.0
        self._closed_iterations = 0
        self.solve_time = 0.0  # wall time of the advances [s]
        self._t_advance = 0.0
        self._problem = problem
        self._max_iter = settings.max_iter if self.warm else settings.max_iter_cold
        self._refinements = 2 if refine else 0
        self._rescales = 2
        self._relaxed = False
        self._grid, self._margin = settings.n_grid, settings.margin
        # a cold solve stops earlier (its plan is polished by the warm solves after it)
        self._ftol = settings.ftol if self.warm else max(settings.ftol, settings.ftol_cold)
        self._run = _SlsqpRun(problem, x0, self._grid, self._margin, self._max_iter,
                              self._ftol)

    def advance(self, *, budget: Budget | None = None, iterations: int | None = None) -> Plan:
        """Continue the solve within ``budget`` and at most ``iterations`` SLSQP
        iterations (None: no limit).

        Returns
        -------
        Plan
            When SLSQP converged, or stopped at its iteration limit or at
            ``iterations``, at a point that passes the verification.

        Raises
        ------
        PlanningError
            SLSQP finished at a point that fails the verification (after the
            refinements): no feasible plan.
        PlanningTimeout
            The budget or ``iterations`` ran out first: call :meth:`advance` again to
            continue (``.solve`` is this object, ``.decision`` the current iterate).
        """
        self._t_advance = _time.perf_counter()
        try:
            return self._advance(budget, iterations)
        finally:
            self.solve_time += _time.perf_counter() - self._t_advance

    def _advance(self, budget: Budget | None, iterations: int | None) -> Plan:
        problem = self._problem
        settings = problem.settings
        name = problem.mode.name.lower()
        run = self._run
        while True:
            before = run.evaluations
            try:
                status = run.advance(budget, iterations)
            except _BudgetExhausted as stop:
                self._count(run, before)
                if stop.timed_out:
                    raise self._timeout(f"{name}: out of budget after "
                                        f"{round(self.evaluations)} evaluations") from None
                raise PlanningError(f"{name}: no feasible plan within {stop.evaluations} "
                                    "evaluations") from None
            self._count(run, before)
            x = run.decision
            if status is _RunStatus.STOPPED:
                # the iterations allowed are done: the first accepted iterate that passes
                # the verification is the plan (checked only where the optimiser's grid
                # is already feasible and the last iteration changed the objective by
                # less than settle_tol of it: a warm start far from the new optimum, as
                # when the receding horizon's target becomes the goal, goes on; each
                # check counts as an evaluation)
                if run.grid_feasible() and run.last_change <= settings.settle_tol:
                    if budget is not None and budget.charge(1.0):
                        raise self._timeout(f"{name}: out of budget after "
                                            f"{round(self.evaluations)} evaluations")
                    self.evaluations += 1.0
                    check = _verify(problem, x)
                    if check >= 0.0:
                        return self._plan(x, run, check, settled=self.parent_settled)
                iterations = 1
                continue
            if iterations is not None:
                iterations -= run.iterations_done
            if not np.all(np.isfinite(x)):
                raise PlanningError(f"{name}: optimiser diverged ({run.message})")
            if run.converged and run.stale and self._rescales > 0:
                # converged relative to an objective far above the one reached (a cold
                # start): once more from here, scaled where it is
                self._rescales -= 1
                self._closed_iterations += run.nit
                run = self._run = _SlsqpRun(problem, x, self._grid, self._margin,
                                            self._max_iter, self._ftol)
                continue
            if run.stalled() and run.margin > 0.0 and not self._relaxed:
                # the margin cannot be met here: once more without it (the verification
                # and the refinements below still guard the grid's gaps)
                self._relaxed = True
                self._closed_iterations += run.nit
                self._margin = 0.0
                run = self._run = _SlsqpRun(problem, x, self._grid, 0.0, self._max_iter,
                                            self._ftol)
                continue
            check = _verify(problem, x)
            if (self._refinements > 0 and -1.0 < check < 0.0
                    and 2 * self._grid <= settings.n_check // 2):
                # violated between the optimiser's grid points: again on a grid twice as
                # fine, with the constraints tightened by the violation seen
                self._refinements -= 1
                self._closed_iterations += run.nit
                self._grid, self._margin = 2 * self._grid, self._margin - 1.5 * check
                run = self._run = _SlsqpRun(problem, x, self._grid, self._margin,
                                            self._max_iter, self._ftol)
                continue
            if not check >= 0.0:
                raise PlanningError(
                    f"{name}: no feasible plan (constraint margin {check:.3g} on the "
                    f"verification grid after {self.iterations} iterations; {run.message})")
            return self._plan(x, run, check, settled=run.converged and self.warm)

    def _timeout(self, message: str) -> PlanningTimeout:
        """The exception for a stop (made here, so that the raising frame holds no
        reference to it: no exception-frame cycle keeps a solve alive)."""
        err = PlanningTimeout(message)
        err.decision = self._run.decision
        err.solve = self
        return err

    def _count(self, run: "_SlsqpRun", before: float) -> None:
        self.evaluations += run.evaluations - before
        self.iterations = self._closed_iterations + run.nit

    def _plan(self, x: np.ndarray, run: "_SlsqpRun", check: float, *,
              settled: bool) -> Plan:
        problem = self._problem
        return Plan(mode=problem.mode, tf=float(x[2 * problem.k + 2]), cost=float(run.fun),
                    iterations=self.iterations, margin=check, settled=settled,
                    solve_time=self.solve_time + _time.perf_counter() - self._t_advance,
                    theta_final=float(problem.split(x[None, :])[5][0]), decision=x,
                    _problem=problem, grid=run._G, grid_margin=run._margin)


class _BudgetExhausted(Exception):
    def __init__(self, evaluations: int, decision: np.ndarray | None = None,
                 timed_out: bool = False) -> None:
        self.evaluations = evaluations
        self.decision = decision
        self.timed_out = timed_out
        super().__init__(evaluations)


def _verify(problem: _Problem, x: np.ndarray, n: int | None = None) -> float:
    """Smallest scaled constraint on an n-point grid (default: the verification grid;
    -inf when not finite)."""
    if not np.all(np.isfinite(x)):
        return -math.inf
    with np.errstate(all="ignore"):
        tr = problem.trajectory(x[None, :], problem.settings.n_check if n is None else n)
        c = problem.constraints(tr, 0.0)
    return float(np.min(c)) if np.all(np.isfinite(c)) else -math.inf


class _RunStatus(IntEnum):
    """How :meth:`_SlsqpRun.advance` returned."""

    #: SLSQP terminated (converged, iteration limit, or a failure; see ``message``).
    FINISHED = 0
    #: The iterations allowed were done; the run waits at an accepted iterate.
    STOPPED = 1


_EXIT_MESSAGES = {0: "Optimization terminated successfully",
                  2: "More equality constraints than independent variables",
                  3: "More than 3*n iterations in LSQ subproblem",
                  4: "Inequality constraints incompatible",
                  5: "Singular matrix E in LSQ subproblem",
                  6: "Singular matrix C in LSQ subproblem",
                  7: "Rank-deficient equality constraint subproblem HFTI",
                  8: "Positive directional derivative for linesearch",
                  9: "Iteration limit reached"}


#: Complex step [-] of the derivatives (along the scaled directions, of order one).
_COMPLEX_STEP = 1e-20


class _SlsqpRun:
    """SLSQP on a G-point grid with constraints tightened by ``margin``, driven by
    SciPy's reverse-communication step (:func:`scipy.optimize._slsqplib.slsqp`, the
    loop of :func:`scipy.optimize.minimize` with ``method="SLSQP"`` written out) so that
    it can stop before any evaluation and continue later with its whole state.

    The programme SLSQP sees is scaled so that its stopping test means what it says:

    - the objective is divided by its value J_ref at the starting point, so SLSQP's
      tolerance ``ftol`` on it is relative (the objective is of order 1e-4);
    - the variables are z with x = x0 + T z, T = D L^-T where D scales the duration by
      its initial value and L L^T is the Gauss-Newton matrix of the scaled objective
      at x0 (from the Jacobian of its residuals, :meth:`_Problem.residuals`): SLSQP's
      quasi-Newton matrix starts at the identity, so its first steps are Gauss-Newton
      steps instead of steepest descent;
    - first derivatives are exact: complex-step derivatives along the columns of T, one
      batched evaluation of the flat map (:class:`_Problem`);
    - the bounds on the duration (and the free heading) are linear constraints (in z
      they are no longer bounds).

    The iterates are those of ``minimize`` on this programme: the same evaluations in
    the same order (objective and constraints at a point from one batch-1 evaluation,
    their Jacobian with the values from one complex batch), the same caching. When a
    budget runs out an evaluation raises :class:`_BudgetExhausted` before it changes
    anything; the next :meth:`advance` performs it.
    """

    def __init__(self, problem: _Problem, x0: np.ndarray, G: int, margin: float,
                 max_iter: int, ftol: float | None = None) -> None:
        settings = problem.settings
        self._ftol = settings.ftol if ftol is None else ftol
        n = problem.n_var
        self._problem = problem
        self._G, self._margin = G, margin
        # the optimiser's step grows faster than the grid (its QP has about 9 G
        # constraints): an evaluation on a grid k times as fine counts k^2 (measured:
        # 2.3 and 8.7 times the time, up to 19 times when the QP is inconsistent, at
        # k = 2 and 4)
        self._weight = (G / settings.n_grid) ** 2
        i_tf = 2 * problem.k + 2
        D = np.ones(n)
        D[i_tf] = max(float(x0[i_tf]), 1.0)
        lb = np.full(n, -np.inf)
        ub = np.full(n, np.inf)
        lb[i_tf], ub[i_tf] = settings.tf_min, problem.tf_hi
        if problem.mode == PlanMode.PASSIVE_FREE_HEADING:
            lb[-1], ub[-1] = problem.goal.theta - math.pi / 2, problem.goal.theta + math.pi / 2
        # bounds as rows (x_i - lb_i) / D_i >= 0 and (ub_i - x_i) / D_i >= 0
        bounded = np.flatnonzero(np.isfinite(lb))
        self._bounds = (bounded, lb[bounded], ub[bounded], D[bounded])
        self._xc = np.clip(np.asarray(x0, dtype=float), lb, ub)
        self._T = np.diag(D)  # until the Gauss-Newton scaling at the first Jacobian
        self._J_ref = None
        self._xl = np.full(n, np.nan)
        self._xu = np.full(n, np.nan)
        self.x = np.zeros(n)
        self.evaluations = 0.0  # weighted as the budget charges them
        self._values = 0  # objective evaluations (PlannerSettings.max_evaluations)
        self.iterations_done = 0  # in the last advance
        self._cache = {"x": None, "xj": None}
        self._sf = {"x": None, "f": None, "g": None}  # minimize's ScalarFunction cache
        self._state = None
        self._need = "start"
        self._max_iter = max_iter
        self._fun = math.nan
        self._f_iterate = math.nan  # the scaled objective at the last accepted iterate
        self._last_change = math.inf

    # -- the scaled programme ---------------------------------------------------------
    def _physical(self, z: np.ndarray) -> np.ndarray:
        return self._xc + self._T @ z

    def _bound_rows(self, x: np.ndarray) -> np.ndarray:
        idx, lo, hi, d = self._bounds
        return np.concatenate([(x[idx] - lo) / d, (hi - x[idx]) / d])

    def _bound_jacobian(self) -> np.ndarray:
        idx, _, _, d = self._bounds
        rows = self._T[idx] / d[:, None]
        return np.concatenate([rows, -rows])

    def _scale(self, J: float, gJ: np.ndarray, gC: np.ndarray, gR: np.ndarray) -> None:
        """Fix J_ref and T from the first Jacobian (taken along the columns of D):
        T = D L^-T with L L^T = 2 gR^T gR / J_ref (plus a small ridge)."""
        self._J_ref = max(abs(J), 1e-12)
        H = 2.0 * (gR.T @ gR) / self._J_ref
        n = H.shape[0]
        H += (1e-6 * np.trace(H) / n + 1e-12) * np.eye(n)
        try:
            L = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            L = np.diag(np.sqrt(np.maximum(np.diag(H), 1e-12)))
        Linv = np.linalg.solve(L, np.eye(n))  # L^-1, lower triangular
        self._T = self._T @ Linv.T
        return Linv

    # -- evaluations (as minimize's: ScalarFunction in front of cached batches) ------
    def _value(self, z: np.ndarray, budget: Budget | None) -> dict:
        cache = self._cache
        if cache["x"] is None or not np.array_equal(cache["x"], z):
            max_evaluations = self._problem.settings.max_evaluations
            if max_evaluations and self._values + 1 > max_evaluations:
                raise _BudgetExhausted(max_evaluations)  # of the objective (a retry's cap)
            self._charge(z, budget)
            self._values += 1
            x = self._physical(z)
            pr = self._problem
            with np.errstate(all="ignore"):
                tr = pr.trajectory(x[None, :], self._G)
                cache["J"] = float(pr.objective(tr, x[None, :])[0]) / self._J_ref
                cache["c"] = np.concatenate([pr.constraints(tr, self._margin)[0],
                                             self._bound_rows(x)])
            cache["x"] = z.copy()
        return cache

    def _jac(self, z: np.ndarray, budget: Budget | None) -> dict:
        cache = self._cache
        if cache["xj"] is None or not np.array_equal(cache["xj"], z):
            self._charge(z, budget)
            x = self._physical(z)
            h = _COMPLEX_STEP
            P = x[None, :] + (1j * h) * self._T.T  # row j: x + i h T[:, j]
            pr = self._problem
            with np.errstate(all="ignore"):
                tr = pr.trajectory(P, self._G)
                J = pr.objective(tr, P)
                C = pr.constraints(tr, self._margin)
                first = self._J_ref is None
                gJ, gC = J.imag / h, C.imag.T / h
                if first:
                    gR = pr.residuals(tr, P).imag.T / h
                    Linv = self._scale(float(J[0].real), gJ, gC, gR)
                    gJ, gC = Linv @ gJ, gC @ Linv.T
                cache["gJ"] = gJ / self._J_ref
                cache["gC"] = np.concatenate([gC, self._bound_jacobian()])
            cache["xj"] = z.copy()
            cache["x"] = z.copy()
            cache["J"] = float(J[0].real) / self._J_ref
            cache["c"] = np.concatenate([C[0].real, self._bound_rows(x)])
        return cache

    def _charge(self, z: np.ndarray, budget: Budget | None) -> None:
        if budget is not None and budget.charge(self._weight):
            raise _BudgetExhausted(round(budget.used), self._physical(z),
                                   timed_out=True)
        self.evaluations += self._weight

    def _f(self, x: np.ndarray, budget) -> float:
        sf = self._sf
        if sf["x"] is None or not np.array_equal(x, sf["x"]):
            sf["x"], sf["f"], sf["g"] = x.copy(), None, None
        if sf["f"] is None:
            sf["f"] = self._value(x.copy(), budget)["J"]
        return sf["f"]

    def _g(self, x: np.ndarray, budget) -> np.ndarray:
        sf = self._sf
        if sf["x"] is None or not np.array_equal(x, sf["x"]):
            sf["x"], sf["f"], sf["g"] = x.copy(), None, None
        if sf["g"] is None:
            sf["g"] = np.atleast_1d(self._jac(x.copy(), budget)["gJ"])
        return sf["g"]

    # -- the loop ---------------------------------------------------------------------
    @property
    def nit(self) -> int:
        """SLSQP iterations so far."""
        return 0 if self._state is None else int(self._state["iter"])

    @property
    def decision(self) -> np.ndarray:
        """The current point in physical units (a trial point inside a line search)."""
        return self._physical(np.asarray(self.x, dtype=float))

    @property
    def fun(self) -> float:
        """The objective J at the last point SLSQP was given (not scaled)."""
        return self._fun if self._J_ref is None else self._fun * self._J_ref

    @property
    def stale(self) -> bool:
        """The objective fell below a quarter of the J_ref it is scaled by (a cold
        start, a warm start far off): its convergence test is loose relative to the
        objective reached."""
        return self._J_ref is not None and self._fun < 0.25

    @property
    def last_change(self) -> float:
        """|f_k - f_(k-1)| / |f_k| of the last iteration (inf before one)."""
        return self._last_change

    @property
    def converged(self) -> bool:
        """SLSQP terminated by its convergence test."""
        return self._state is not None and self._state["mode"] == 0

    @property
    def message(self) -> str:
        mode = 0 if self._state is None else self._state["mode"]
        return _EXIT_MESSAGES.get(mode, f"exit mode {mode}")

    def advance(self, budget: Budget | None, iterations: int | None) -> _RunStatus:
        """Run until SLSQP terminates (FINISHED) or, at an accepted iterate,
        ``iterations`` iterations were done in this call (STOPPED); raises
        :class:`_BudgetExhausted` (resumable) when the budget runs out."""
        x = self.x
        iter0 = self.nit
        self.iterations_done = 0
        if self._need == "done":
            return _RunStatus.FINISHED
        if self._need == "start":
            # the Jacobian first (it fixes the scaling), then as minimize: f and g at
            # x0, then the constraints' normals and values
            self._jac(x, budget)
            self._fx = self._f(x, budget)
            self._gx = self._g(x, budget)
            self._setup(budget)
            self._f_iterate = self._fx
            self._need = "call"
        while True:
            if self._need == 1:
                self._fx = self._f(x, budget)
                self._d[:] = self._value(x, budget)["c"]
                self._need = "call"
            elif self._need == -1:
                if self._f_iterate != self._fx:  # a new accepted iterate
                    self._last_change = (abs(self._fx - self._f_iterate)
                                         / max(abs(self._fx), 1e-300))
                    self._f_iterate = self._fx
                if iterations is not None and self.nit - iter0 >= iterations:
                    self.iterations_done = self.nit - iter0
                    return _RunStatus.STOPPED
                self._gx = self._g(x, budget)
                self._C[:] = self._jac(x, budget)["gC"]
                self._need = "call"
            _slsqp_step(self._state, self._fx, self._gx, self._C, self._d, x, self._mult,
                        self._xl, self._xu, self._buffer, self._indices)
            self._fun = float(self._fx)
            mode = self._state["mode"]
            if abs(mode) != 1:
                self.iterations_done = self.nit - iter0
                self._need = "done"
                return _RunStatus.FINISHED
            self._need = mode

    def grid_feasible(self) -> bool:
        """The current point meets the constraints (without the margin) on the
        optimiser's grid."""
        return self._state is not None and float(np.min(self._d)) >= -self._margin

    @property
    def margin(self) -> float:
        """The margin of the constraints on this run's grid."""
        return self._margin

    def stalled(self) -> bool:
        """SLSQP stopped short of convergence at a point that violates the tightened
        constraints (near the programme's feasibility limit: the margin cannot be met
        there)."""
        return (self._state is not None and not self.converged
                and float(np.min(self._d)) < -self._ftol)

    def _setup(self, budget) -> None:
        """Workspace of the SLSQP step (as minimize allocates it)."""
        n = self._problem.n_var
        C = self._jac(self.x, budget)["gC"]
        m = C.shape[0]
        acc = self._ftol
        self._state = {"acc": acc, "alpha": 0.0, "f0": 0.0, "gs": 0.0, "h1": 0.0, "h2": 0.0,
                       "h3": 0.0, "h4": 0.0, "t": 0.0, "t0": 0.0, "tol": 10.0 * acc,
                       "exact": 0, "inconsistent": 0, "reset": 0, "iter": 0,
                       "itermax": int(self._max_iter), "line": 0, "m": m, "meq": 0,
                       "mode": 0, "n": n}
        self._indices = np.zeros([max(m + 2 * n + 2, 1)], dtype=np.int32)
        # minimize's worst case of the step's workspace, with no equality constraints
        size = n * (n + 1) // 2 + 3 * m * n + 9 * m + 8 * n * n + 35 * n + 28
        self._buffer = np.zeros(max(size, 1), dtype=np.float64)
        self._mult = np.zeros([max(1, m + 2 * n + 2)], dtype=np.float64)
        self._C = np.zeros([max(1, m), n], dtype=np.float64, order="F")
        self._d = np.zeros([max(1, m)], dtype=np.float64)
        self._C[:] = C
        self._d[:] = self._value(self.x, budget)["c"]
