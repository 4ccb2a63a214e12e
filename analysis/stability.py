"""Linear stability checks of a recorded run.

Three checks, each from the log alone plus the plain models of :mod:`walkassist.models`:

1. :func:`plant_stability` -- the walker under the logged gains, linearised at every
   logged state (central differences of
   :func:`walkassist.models.walker.dynamics.derivatives`): poles over time and a
   verdict per controller-mode segment. In passive segments the speed dynamics must not
   gain energy: the motors' power ``tau_r w_r + tau_l w_l`` is <= 0 and the symmetric
   part of ``M A_s`` (``M = diag(m, I33)``, ``A_s`` the Jacobian of (v-dot, omega-dot)
   in (v, omega)) is negative semidefinite, i.e. the kinetic energy
   ``(m v^2 + I33 omega^2) / 2`` of a perturbation does not grow. Active segments with
   speed poles in the right half plane are flagged.
2. :func:`loop_margins` -- the user-walker loop of a closed-loop human model
   (:mod:`walkassist.models.human.speed`) linearised at an operating point: the loop
   transfer function from the walker's speed back to itself, gain and phase margins
   (python-control).
3. :func:`coupling_stability` -- the co-simulation coupling: each component as a linear
   system ``(A, B, C, D)`` around the logged operating point, the discrete-time map of
   one macro step of Jacobi or Gauss-Seidel with zero-order hold at step ``H``, its
   spectral radius, and the largest stable step.

The coupled map (see :func:`coupled_map`) acts on the stacked component states and the
inputs each component last received, ``w = (x_1 .. x_N, u_1 .. u_N)``: a component's
output is ``y_i = C_i x_i + D_i u_i`` with the inputs of its last step, as an FMU that
computes its outputs in ``doStep`` reports them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, Mapping, Sequence
import control
import numpy as np
import scipy.linalg

from ..errors import RecordingError
from ..models import slope as slopes
from ..models.human import speed as speed_user
from ..models.walker.dynamics import WalkerParameters, derivatives
from ..recording.reader import Run
from .metrics import MODE_NAMES

__all__ = [
    "Algorithm",
    "LinearComponent",
    "walker_parameters",
    "walker_slope",
    "walker_jacobian",
    "PlantStability",
    "SegmentVerdict",
    "plant_stability",
    "LoopMargins",
    "loop_margins",
    "speed_user_component",
    "walker_component",
    "coupled_map",
    "reduce_component",
    "connected_part",
    "spectral_radius",
    "largest_stable_step",
    "CouplingStability",
    "coupling_stability",
    "run_components",
]

_STATE = ("x", "y", "theta", "v", "omega")
_WALKER_OUTPUTS = ("x", "y", "theta", "v", "omega", "alpha", "z")
_TOL = 1e-9


class Algorithm(Enum):
    """Co-simulation coupling algorithms."""

    JACOBI = "jacobi"
    GAUSS_SEIDEL = "gauss-seidel"


# -- the walker's plain model ---------------------------------------------------

def walker_parameters(run: Run):
    """The walker's physical parameters as recorded (paper defaults where absent)."""
    defaults = WalkerParameters()
    values = {}
    for name in ("m", "I11", "I22", "I33", "I13", "r", "b", "g", "tau_max"):
        value = run.first(f"walker.{name}")
        values[name] = value if math.isfinite(value) else getattr(defaults, name)
    return WalkerParameters(**values)


def walker_slope(run: Run):
    """The slope profile the walker was run on, from its recorded parameters."""
    kind = run.first("walker.slope_type", 0.0)
    if kind == 1:
        return slopes.LogisticSlope(h=run.first("walker.slope_h", 0.2),
                                    k=run.first("walker.slope_k", 2.0),
                                    y0=run.first("walker.slope_y0", 3.0))
    if kind == 2 and "walker.slope_table" in run:
        return slopes.PiecewiseCubicSlope.from_text(str(run["walker.slope_table"][0]))
    return slopes.FlatSlope()


def _central_difference(func: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
                        rel_step: float) -> np.ndarray:
    x0 = np.asarray(x0, dtype=float)
    f0 = np.asarray(func(x0), dtype=float)
    jac = np.empty((f0.size, x0.size))
    for j in range(x0.size):
        h = rel_step * max(1.0, abs(x0[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        jac[:, j] = (np.asarray(func(xp)) - np.asarray(func(xm))) / (2.0 * h)
    return jac


def walker_jacobian(state, F: float, K_r: float, K_l: float, params, slope, *,
                    rel_step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of the walker's equations at one state and input.

    Parameters
    ----------
    state : sequence of float
        ``(x, y, theta, v, omega)`` [m, m, rad, m/s, rad/s].
    F : float
        User force [N].
    K_r, K_l : float
        Gains [N m s/rad].
    params : WalkerParameters
    slope : Slope
    rel_step : float, default 1e-6
        Central-difference step relative to max(1, |value|).

    Returns
    -------
    A : ndarray, shape (5, 5)
        d(state-dot)/d(state).
    B : ndarray, shape (5, 3)
        d(state-dot)/d(F, K_r, K_l).
    """
    def f(z):
        s = tuple(z[:5]) + (0.0, 0.0)
        return np.array(derivatives(s, z[5], z[6], z[7], params, slope)[:5])

    z0 = np.concatenate([np.asarray(state, dtype=float)[:5], [F, K_r, K_l]])
    jac = _central_difference(f, z0, rel_step)
    return jac[:, :5], jac[:, 5:]


def _walker_outputs(z: np.ndarray, params, slope) -> np.ndarray:
    """(x, y, theta, v, omega, alpha, z) at state z[:5]."""
    height, dz, _, _ = slope.derivatives(float(z[1]))
    return np.array([z[0], z[1], z[2], z[3], z[4], math.atan(dz), height])


# -- check 1: poles along the run --------------------------------------------------

@dataclass(frozen=True)
class SegmentVerdict:
    """The verdict on one stretch of constant controller mode.

    Attributes
    ----------
    mode : int
        Controller mode code (:data:`~walkassist.analysis.metrics.MODE_NAMES`).
    t_start, t_end : float
        The segment [s].
    max_speed_pole_real : float
        Largest real part of the (v, omega) poles in the segment [1/s].
    max_energy_rate : float
        Largest eigenvalue of sym(M A_s) [W s^2/m^2 scale]; <= 0 means a perturbation of
        the speeds cannot gain kinetic energy.
    max_motor_power : float
        Largest motor power tau_r w_r + tau_l w_l in the segment [W].
    ok : bool
    reason : str
        One sentence for the report.
    """

    mode: int
    t_start: float
    t_end: float
    max_speed_pole_real: float
    max_energy_rate: float
    max_motor_power: float
    ok: bool
    reason: str


@dataclass(frozen=True)
class PlantStability:
    """Poles of the walker linearised along a run.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s].
    poles : ndarray of complex, shape (n, 5)
        Eigenvalues of the full Jacobian A(t) [1/s], sorted by real part.
    speed_poles : ndarray of complex, shape (n, 2)
        Eigenvalues of the (v, omega) block [1/s].
    energy_rate : ndarray, shape (n,)
        Largest eigenvalue of sym(M A_s), M = diag(m, I33).
    motor_power : ndarray, shape (n,)
        tau_r w_r + tau_l w_l [W].
    mode : ndarray of int, shape (n,)
    segments : tuple of SegmentVerdict
    """

    time: np.ndarray
    poles: np.ndarray
    speed_poles: np.ndarray
    energy_rate: np.ndarray
    motor_power: np.ndarray
    mode: np.ndarray
    segments: tuple[SegmentVerdict, ...]

    @property
    def ok(self) -> bool:
        """Every segment passed."""
        return all(s.ok for s in self.segments)


def _logged_inputs(run: Run, t: np.ndarray):
    """The walker's inputs over each interval [t_k, t_k+1), shape (n,) each.

    A step message holds the inputs the component was stepped with to reach its time,
    so the inputs of the interval starting at t_k are those logged at t_k+1 (the last
    sample keeps its own). This also skips the initialisation message's start values.
    """
    F = run.at("walker.F", t) if "walker.F" in run else run.at("human.F", t)
    K_r = run.at("walker.K_r", t) if "walker.K_r" in run else run.at("controller.K_r", t)
    K_l = run.at("walker.K_l", t) if "walker.K_l" in run else run.at("controller.K_l", t)
    shift = np.minimum(np.arange(t.size) + 1, t.size - 1)
    return (np.asarray(F)[shift], np.asarray(K_r)[shift], np.asarray(K_l)[shift])


def plant_stability(run: Run, *, stride: int = 1) -> PlantStability:
    """Linearise the walker at every ``stride``-th logged sample and judge each segment.

    Parameters
    ----------
    run : Run
    stride : int, default 1
        Use every ``stride``-th sample (the verdicts use the same samples).

    Returns
    -------
    PlantStability
    """
    for key in ("walker.x", "walker.y", "walker.theta", "walker.v", "walker.omega"):
        if key not in run:
            raise RecordingError(f"cannot linearise the walker: {key} was not recorded",
                                 path=run.path)
    params = walker_parameters(run)
    slope = walker_slope(run)
    t_all = run.time("walker")
    idx = np.arange(0, t_all.size, max(1, int(stride)))
    t = t_all[idx]
    F, K_r, K_l = (np.asarray(a)[idx] for a in _logged_inputs(run, t_all))
    states = np.column_stack([run[f"walker.{n}"][idx] for n in _STATE])
    mode = (np.round(run.at("controller.mode", t)).astype(int)
            if "controller.mode" in run else np.full(t.shape, -1))
    M = np.diag([params.m, params.I33])
    poles = np.empty((t.size, 5), dtype=complex)
    speed = np.empty((t.size, 2), dtype=complex)
    energy = np.empty(t.size)
    power = np.empty(t.size)
    r, b = params.r, params.b
    for k in range(t.size):
        A, _ = walker_jacobian(states[k], F[k], K_r[k], K_l[k], params, slope)
        ev = np.linalg.eigvals(A)
        poles[k] = ev[np.argsort(ev.real)]
        As = A[3:5, 3:5]
        sv = np.linalg.eigvals(As)
        speed[k] = sv[np.argsort(sv.real)]
        MA = M @ As
        energy[k] = float(np.max(np.linalg.eigvalsh(0.5 * (MA + MA.T))))
        v, w = states[k, 3], states[k, 4]
        w_r, w_l = (v + b * w) / r, (v - b * w) / r
        tau_r = min(max(-K_r[k] * w_r, -params.tau_max), params.tau_max)
        tau_l = min(max(-K_l[k] * w_l, -params.tau_max), params.tau_max)
        power[k] = tau_r * w_r + tau_l * w_l
    segments = _segment_verdicts(t, mode, speed, energy, power, params)
    return PlantStability(time=t, poles=poles, speed_poles=speed, energy_rate=energy,
                          motor_power=power, mode=mode, segments=segments)


def _segment_verdicts(t, mode, speed, energy, power, params) -> tuple[SegmentVerdict, ...]:
    out = []
    if t.size == 0:
        return ()
    starts = np.flatnonzero(np.concatenate([[True], mode[1:] != mode[:-1]]))
    ends = np.concatenate([starts[1:], [t.size]])
    # scale for the tolerances: the torque limit times the top wheel speed
    for s, e in zip(starts, ends):
        code = int(mode[s])
        re = float(np.max(speed[s:e].real))
        er = float(np.max(energy[s:e]))
        pw = float(np.max(power[s:e]))
        t_end = float(t[e]) if e < t.size else float(t[-1])
        name = MODE_NAMES.get(code, "unknown mode")
        if code in (0, 1):
            tol_e = _TOL * max(1.0, params.m)
            ok = er <= tol_e and pw <= 1e-9
            if ok:
                reason = (f"passive: motor power <= 0 (max {pw:.3g} W) and the speed "
                          f"dynamics are dissipative (max energy rate {er:.3g})")
            else:
                why = []
                if pw > 1e-9:
                    why.append(f"the motors inject power (max {pw:.3g} W)")
                if er > tol_e:
                    why.append(f"a speed perturbation can gain energy (rate {er:.3g})")
                reason = "passive segment violated: " + " and ".join(why)
        elif code == 4:
            ok, reason = True, "done: not judged"
        else:
            ok = re <= _TOL
            reason = (f"{name}: speed poles in the left half plane (max Re {re:.3g} 1/s)"
                      if ok else
                      f"{name}: FLAGGED, speed poles in the right half plane "
                      f"(max Re {re:.3g} 1/s)")
        out.append(SegmentVerdict(mode=code, t_start=float(t[s]), t_end=t_end,
                                  max_speed_pole_real=re, max_energy_rate=er,
                                  max_motor_power=pw, ok=ok, reason=reason))
    return tuple(out)


# -- linear components and the coupled map -------------------------------------------

@dataclass(frozen=True)
class LinearComponent:
    """A component linearised around an operating point: x' = A x + B u, y = C x + D u.

    Deviations from the operating point; a static component has zero states.

    Attributes
    ----------
    name : str
    inputs, outputs : tuple of str
        Variable names; a connection joins an output and an input of the same name
        in two different components.
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, len(inputs))
    C : ndarray, shape (len(outputs), n)
    D : ndarray, shape (len(outputs), len(inputs))
    """

    name: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    def to_control(self):
        """The component as a python-control ``TransferFunction`` matrix (outputs x inputs)."""
        if self.n_states == 0:
            return control.tf(self.D.tolist(), [[[1.0]] * len(self.inputs)] * len(self.outputs))
        return control.ss2tf(control.ss(self.A, self.B, self.C, self.D))


def _orth(matrix: np.ndarray, rtol: float) -> np.ndarray:
    if matrix.size == 0:
        return np.zeros((matrix.shape[0], 0))
    u, sv, _ = np.linalg.svd(matrix, full_matrices=False)
    if sv.size == 0 or sv[0] == 0.0:
        return np.zeros((matrix.shape[0], 0))
    return u[:, sv > rtol * sv[0]]


def reduce_component(comp: LinearComponent, inputs: Sequence[str], outputs: Sequence[str], *,
                     rtol: float = 1e-7) -> LinearComponent:
    """The part of ``comp`` seen from ``inputs`` to ``outputs``: controllable from those
    inputs and observable from those outputs (orthonormal Krylov bases, singular values
    below ``rtol`` times the largest dropped). Modes it removes, e.g. the walker's
    position and heading integrators seen from F to v on flat ground, cannot take part in
    the coupling."""
    ii = [comp.inputs.index(n) for n in inputs]
    oo = [comp.outputs.index(n) for n in outputs]
    A, B, C, D = comp.A, comp.B[:, ii], comp.C[oo, :], comp.D[np.ix_(oo, ii)]
    n = comp.n_states
    if n:
        scale = max(1.0, float(np.max(np.abs(A))))
        blocks, Bk = [], B.copy()
        for _ in range(n):
            blocks.append(Bk)
            Bk = (A / scale) @ Bk
        Q = _orth(np.hstack(blocks), rtol) if blocks else np.zeros((n, 0))
        A, B, C = Q.T @ A @ Q, Q.T @ B, C @ Q
        m = A.shape[0]
        rows, Ck = [], C.copy()
        for _ in range(m):
            rows.append(Ck)
            Ck = Ck @ (A / scale)
        P = _orth(np.vstack(rows).T, rtol) if rows and m else np.zeros((m, 0))
        A, B, C = P.T @ A @ P, P.T @ B, C @ P
    return LinearComponent(name=comp.name, inputs=tuple(inputs), outputs=tuple(outputs),
                           A=A, B=B, C=C, D=D)


def connected_part(components: Sequence[LinearComponent]) -> list[LinearComponent]:
    """Each component reduced to its connected inputs and outputs (connections by name
    between different components); components without any connection are dropped."""
    comps = list(components)
    used_in = {i: [n for n in c.inputs
                   if any(n in d.outputs for j, d in enumerate(comps) if j != i)]
               for i, c in enumerate(comps)}
    used_out = {i: [n for n in c.outputs
                    if any(n in d.inputs for j, d in enumerate(comps) if j != i)]
                for i, c in enumerate(comps)}
    return [reduce_component(c, used_in[i], used_out[i]) for i, c in enumerate(comps)
            if used_in[i] or used_out[i]]


def _zoh(comp: LinearComponent, step: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = comp.n_states, len(comp.inputs)
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, m))
    big = np.zeros((n + m, n + m))
    big[:n, :n] = comp.A * step
    big[:n, n:] = comp.B * step
    e = scipy.linalg.expm(big)
    return e[:n, :n], e[:n, n:]


def _feedthrough_order(components: Sequence[LinearComponent]) -> list[int]:
    # Gauss-Seidel order of the master: components without direct feedthrough first.
    return sorted(range(len(components)),
                  key=lambda i: 1 if np.any(components[i].D != 0.0) else 0)


def coupled_map(components: Sequence[LinearComponent], step: float,
                algorithm: Algorithm = Algorithm.JACOBI, *,
                order: Sequence[str] | None = None) -> np.ndarray:
    """The linear map of one co-simulation macro step.

    Parameters
    ----------
    components : sequence of LinearComponent
        Connected by name (output ``p`` of one feeds input ``p`` of another); inputs
        that no other component provides stay at their operating point.
    step : float
        Communication step H [s]; inputs are held over the step (zero-order hold).
    algorithm : Algorithm, default Algorithm.JACOBI
        JACOBI: every component reads the outputs of time t_n, then all step.
        GAUSS_SEIDEL: the components step one after the other, each reading the newest
        outputs (of t_n+1 for those already stepped).
    order : sequence of str, optional
        Gauss-Seidel order by component name (names of no component are skipped, the
        components it leaves out step last); default: components without direct
        feedthrough first, otherwise in the given order.

    Returns
    -------
    ndarray, shape (n, n)
        The map of ``w = (x_1 .. x_N, u_1 .. u_N)``, n = total states + total inputs.
    """
    comps = list(components)
    algorithm = Algorithm(algorithm)
    ns = [c.n_states for c in comps]
    nu = [len(c.inputs) for c in comps]
    xs = np.cumsum([0] + ns)
    us = xs[-1] + np.cumsum([0] + nu)
    size = int(us[-1])
    zoh = [_zoh(c, step) for c in comps]
    sources = {}
    for j, c in enumerate(comps):
        for k, name in enumerate(c.outputs):
            sources.setdefault(name, []).append((j, k))
    links = []  # for each component, (input index, source component, source output index)
    for i, c in enumerate(comps):
        li = []
        for k, name in enumerate(c.inputs):
            src = [(j, o) for j, o in sources.get(name, ()) if j != i]
            if src:
                li.append((k, src[0][0], src[0][1]))
        links.append(li)
    if order is None:
        seq = _feedthrough_order(comps)
    else:
        by_name = {c.name: i for i, c in enumerate(comps)}
        seq = [by_name[n] for n in order if n in by_name] + [
            i for i in range(len(comps)) if comps[i].name not in order]

    def output(j, x, u):
        return comps[j].C @ x[j] + comps[j].D @ u[j]

    def macro_step(w):
        x = [w[xs[i]:xs[i + 1]].copy() for i in range(len(comps))]
        u = [w[us[i]:us[i + 1]].copy() for i in range(len(comps))]
        y = [output(j, x, u) for j in range(len(comps))]
        if algorithm is Algorithm.JACOBI:
            u_new = [np.zeros(nu[i]) for i in range(len(comps))]
            for i in range(len(comps)):
                for k, j, o in links[i]:
                    u_new[i][k] = y[j][o]
            for i in range(len(comps)):
                phi, gam = zoh[i]
                x[i] = phi @ x[i] + gam @ u_new[i]
            u = u_new
        else:
            for i in seq:
                ui = np.zeros(nu[i])
                for k, j, o in links[i]:
                    ui[k] = y[j][o]
                phi, gam = zoh[i]
                x[i] = phi @ x[i] + gam @ ui
                u[i] = ui
                y[i] = output(i, x, u)
        return np.concatenate(x + u) if size else np.zeros(0)

    eye = np.eye(size)
    return np.column_stack([macro_step(eye[:, c]) for c in range(size)]) if size else eye


def spectral_radius(matrix: np.ndarray) -> float:
    """Largest eigenvalue magnitude (0 for an empty matrix)."""
    return float(np.max(np.abs(np.linalg.eigvals(matrix)))) if matrix.size else 0.0


def _monolithic(components: Sequence[LinearComponent]) -> np.ndarray:
    """The coupled continuous system's A (only valid without direct feedthrough)."""
    # x' = A x + B u, u = L y, y = C x (+ D u: ignored here; see coupling_stability)
    comps = list(components)
    n = sum(c.n_states for c in comps)
    A = scipy.linalg.block_diag(*[c.A for c in comps]) if n else np.zeros((0, 0))
    xs = np.cumsum([0] + [c.n_states for c in comps])
    for i, ci in enumerate(comps):
        for k, name in enumerate(ci.inputs):
            for j, cj in enumerate(comps):
                if j != i and name in cj.outputs:
                    o = cj.outputs.index(name)
                    A[xs[i]:xs[i + 1], xs[j]:xs[j + 1]] += np.outer(ci.B[:, k], cj.C[o])
                    break
    return A


def largest_stable_step(components: Sequence[LinearComponent],
                        algorithm: Algorithm = Algorithm.JACOBI, *,
                        h_min: float = 1e-4, h_max: float = 10.0, n_grid: int = 120,
                        bound: Callable[[float], float] | None = None,
                        rtol: float = 1e-9, order: Sequence[str] | None = None) -> float:
    """The largest communication step H such that every step in (0, H] is stable.

    Stable at H means ``spectral_radius(coupled_map(H)) <= bound(H) (1 + 1e-9)``, with
    ``bound`` 1 by default and ``order`` the Gauss-Seidel order of :func:`coupled_map`.
    The step is bracketed on a geometric grid of ``n_grid`` points from ``h_min`` to
    ``h_max`` [s], then bisected to relative ``rtol``.

    Returns
    -------
    float
        [s]; ``inf`` if stable on the whole grid, 0 if unstable already at ``h_min``.
    """
    bound = bound or (lambda h: 1.0)

    def stable(h):
        return spectral_radius(coupled_map(components, h, algorithm, order=order)) \
            <= bound(h) * (1 + 1e-9)

    grid = np.geomspace(h_min, h_max, n_grid)
    if not stable(grid[0]):
        return 0.0
    lo = grid[0]
    for h in grid[1:]:
        if not stable(h):
            hi = h
            break
        lo = h
    else:
        return math.inf
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return float(lo)


# -- the run's components, linearised ---------------------------------------------

def walker_component(run: Run, index: int) -> LinearComponent:
    """The walker linearised at its ``index``-th logged sample (plain model).

    Inputs ``F``, ``K_r``, ``K_l``; outputs ``x, y, theta, v, omega, alpha, z``.
    """
    params = walker_parameters(run)
    slope = walker_slope(run)
    t = run.time("walker")
    F, K_r, K_l = _logged_inputs(run, t)
    state = np.array([run[f"walker.{n}"][index] for n in _STATE])
    A, B = walker_jacobian(state, F[index], K_r[index], K_l[index], params, slope)
    C = _central_difference(lambda z: _walker_outputs(z, params, slope), state, 1e-6)
    return LinearComponent(name="walker", inputs=("F", "K_r", "K_l"),
                           outputs=_WALKER_OUTPUTS, A=A, B=B, C=C,
                           D=np.zeros((len(_WALKER_OUTPUTS), 3)))


_SPEED_USER_PARAMS = ("v_ref", "K_p", "K_i", "T_m", "F_max", "F_start")


def _is_speed_user(run: Run) -> bool:
    """The run's human is a closed-loop user: it reads the walker's speed."""
    return "human" in run.components and "v" in run.inputs("human")


def speed_user_component(run: Run, index: int) -> LinearComponent:
    """The speed-keeping user (:mod:`walkassist.models.human.speed`) linearised at the
    ``index``-th walker sample: states (q, F), input ``v``, output ``F``."""
    defaults = speed_user.SpeedUserParameters()
    values = {n: run.first(f"human.{n}", getattr(defaults, n)) for n in _SPEED_USER_PARAMS}
    p = speed_user.SpeedUserParameters(**values)
    t = run.time("walker")[index]
    v = float(run["walker.v"][index])
    F = float(run.at("human.F", np.array([t]))[0])
    if "human.q" in run:
        q = float(run.at("human.q", np.array([t]))[0])
    else:  # unsaturated steady state: the command equals the force
        q = (F - p.K_p * (p.v_ref - v)) / p.K_i if p.K_i > 0 else 0.0
    jac = _central_difference(
        lambda z: np.array(speed_user.derivatives((z[0], z[1]), z[2], p)), np.array([q, F, v]), 1e-6)
    return LinearComponent(name="human", inputs=("v",), outputs=("F",),
                           A=jac[:, :2], B=jac[:, 2:], C=np.array([[0.0, 1.0]]),
                           D=np.zeros((1, 1)))


def run_components(run: Run, index: int) -> tuple[list[LinearComponent], list[str]]:
    """The run's components linearised at the ``index``-th walker sample.

    Returns
    -------
    components : list of LinearComponent
    notes : list of str
        How each component was treated, for the report.
    """
    comps = [walker_component(run, index)]
    notes = ["walker: central differences of the plain model "
             "(walkassist.models.walker.dynamics) at the logged state and inputs"]
    if _is_speed_user(run):
        comps.append(speed_user_component(run, index))
        notes.append("human: the speed-keeping user (walkassist.models.human.speed) "
                     "linearised at the logged speed and force")
    elif "human" in run.components:
        notes.append("human: open-loop (its force depends on time only): no feedback "
                     "path, it does not enter the coupled map")
    if "controller" in run.components:
        notes.append("controller: between re-plans its gains follow the stored plan and "
                     "do not depend on its inputs, so at the communication step it is a "
                     "held source; its feedback acts once per re-plan period (check 1 "
                     "judges the loop it closes)")
    return comps, notes


@dataclass(frozen=True)
class CouplingStability:
    """The coupling check at one or more operating points.

    Attributes
    ----------
    algorithm : Algorithm
    step_size : float
        The run's communication step [s].
    times : ndarray, shape (n_points,)
        The operating points [s].
    rho : ndarray, shape (n_points,)
        Spectral radius of the co-simulation map at the run's step.
    rho_exact : ndarray, shape (n_points,)
        Spectral radius of the exact discretisation exp(A_cl H) of the coupled
        continuous system (what a monolithic solver would give).
    max_stable_step : ndarray, shape (n_points,)
        Largest stable step [s] (``inf``: stable up to 10 s).
    rho_other : ndarray, shape (n_points,)
        Spectral radius with the other algorithm, for comparison.
    notes : tuple of str
    """

    algorithm: Algorithm
    step_size: float
    times: np.ndarray
    rho: np.ndarray
    rho_exact: np.ndarray
    max_stable_step: np.ndarray
    rho_other: np.ndarray
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def ok(self) -> bool:
        """The run's step is within the largest stable step at every operating point."""
        return bool(np.all(self.step_size <= self.max_stable_step))

    @property
    def verdict(self) -> str:
        h = float(np.min(self.max_stable_step)) if self.max_stable_step.size else math.inf
        limit = "above 10 s" if math.isinf(h) else f"{h:.4g} s"
        if self.ok:
            return (f"stable: the step {self.step_size:.4g} s is within the largest stable "
                    f"step ({limit}) at every operating point")
        return (f"UNSTABLE: the step {self.step_size:.4g} s exceeds the largest stable "
                f"step ({limit})")


def _run_algorithm(run: Run) -> Algorithm:
    """The run's coupling algorithm: ``algorithm`` of the provenance (as the master ran
    it), else, for older recordings without it, the ``--algorithm`` of the recorded
    command line, else Gauss-Seidel (the default of the shipped systems,
    docs/architecture.md)."""
    provenance = run.metadata.get("walkassist.provenance", {})
    candidates = [provenance.get("algorithm", ""),
                  run.metadata.get("walkassist.parameters", {}).get("algorithm", "")]
    try:
        argv = json.loads(provenance.get("command_line", "[]"))
    except ValueError:
        argv = []
    if isinstance(argv, list):
        for k, arg in enumerate(argv):
            if arg == "--algorithm" and k + 1 < len(argv):
                candidates.append(argv[k + 1])
            elif isinstance(arg, str) and arg.startswith("--algorithm="):
                candidates.append(arg.split("=", 1)[1])
    for text in candidates:
        text = str(text).strip('"').lower().replace("_", "-")
        if text in ("jacobi", "gauss-seidel"):
            return Algorithm(text)
    return Algorithm.GAUSS_SEIDEL


def _run_order(run: Run) -> list[str] | None:
    """The stepping order the master recorded for a Gauss-Seidel run (``coupling_order``
    of the provenance), else None."""
    provenance = run.metadata.get("walkassist.provenance", {})
    if provenance.get("algorithm") != Algorithm.GAUSS_SEIDEL.value:
        return None
    try:
        order = json.loads(provenance.get("coupling_order", "null"))
    except ValueError:
        return None
    return [str(n) for n in order] if isinstance(order, list) else None


def coupling_stability(run: Run, *, n_points: int = 5,
                       algorithm: Algorithm | None = None) -> CouplingStability:
    """Judge the co-simulation coupling at ``n_points`` operating points of the run.

    Stable at a step H means the co-simulation map grows no faster than the exact
    coupled system: ``rho(H) <= max(1, rho_exact(H))`` (the kinematic integrators of
    the walker have poles at 0, so 1 is the floor; an unstable plant is check 1's
    business, not the coupling's).

    Parameters
    ----------
    run : Run
    n_points : int, default 5
        Operating points evenly spaced over the run's samples.
    algorithm : Algorithm, optional
        Default: the run's (``algorithm`` in the provenance metadata, else the
        ``--algorithm`` of the recorded command line), else Gauss-Seidel, the
        master's default. For a Gauss-Seidel run, the recorded ``coupling_order`` is
        the order of the map (see :func:`coupled_map`).
    """
    algo = Algorithm(algorithm) if algorithm is not None else _run_algorithm(run)
    other = Algorithm.JACOBI if algo is Algorithm.GAUSS_SEIDEL else Algorithm.GAUSS_SEIDEL
    # Gauss-Seidel in the order the master stepped the run, when it says (its order
    # comes from the FMUs' declared dependencies, the default one from the linearised)
    order = _run_order(run) if algo is Algorithm.GAUSS_SEIDEL else None
    step = run.step_size
    t = run.time("walker")
    idx = np.unique(np.linspace(0, t.size - 1, max(1, n_points)).round().astype(int))
    rho, rho_x, h_max, rho_o = [], [], [], []
    notes: list[str] = []
    n_states = []
    for i in idx:
        comps, notes = run_components(run, int(i))
        comps = connected_part(comps)
        n_states.append(sum(c.n_states for c in comps))
        A_cl = _monolithic(comps)

        def bound(h, A_cl=A_cl):
            return max(1.0, spectral_radius(scipy.linalg.expm(A_cl * h)))

        rho.append(spectral_radius(coupled_map(comps, step, algo, order=order)))
        rho_o.append(spectral_radius(coupled_map(comps, step, other)))
        rho_x.append(spectral_radius(scipy.linalg.expm(A_cl * step)))
        h_max.append(largest_stable_step(comps, algo, bound=bound, n_grid=60, order=order))
    if order is not None:
        notes = notes + ["Gauss-Seidel in the recorded stepping order: " + ", ".join(order)]
    if max(n_states, default=0) == 0:
        notes = notes + ["no feedback path joins two components at the communication "
                         "step: the coupled map is empty and the coupling cannot "
                         "destabilise the run at any step"]
    else:
        notes = notes + ["each component reduced to the part controllable from its "
                         "connected inputs and observable from its connected outputs "
                         f"({max(n_states)} coupled states)"]
    return CouplingStability(algorithm=algo, step_size=step, times=t[idx],
                             rho=np.array(rho), rho_exact=np.array(rho_x),
                             max_stable_step=np.array(h_max), rho_other=np.array(rho_o),
                             notes=tuple(notes))


# -- check 2: the user-walker loop ---------------------------------------------------

@dataclass(frozen=True)
class LoopMargins:
    """Margins of a single loop L(s), negative feedback convention.

    Attributes
    ----------
    loop : control.TransferFunction
        L(s): the open loop, cut at the walker's speed.
    gain_margin : float
        [1] (``inf`` if the phase never crosses -180 deg).
    phase_margin : float
        [deg] (``inf`` if |L| never crosses 1).
    gain_crossover, phase_crossover : float
        Frequencies [rad/s] (NaN if none).
    closed_loop_poles : ndarray of complex
        Poles of L / (1 + L) [1/s].
    time : float
        The operating point [s].
    """

    loop: object
    gain_margin: float
    phase_margin: float
    gain_crossover: float
    phase_crossover: float
    closed_loop_poles: np.ndarray
    time: float = math.nan

    @property
    def stable(self) -> bool:
        return bool(np.all(self.closed_loop_poles.real < 0))


#: Crossovers below this frequency [rad/s] are not margins: a loop with poles at s = 0
#: (an integrating user, an undamped wheel) starts at -180 deg, and round-off moves the
#: phase across it at 1e-7 rad/s.
MARGIN_FREQUENCY_FLOOR = 1e-3


def _margins(L, time: float) -> LoopMargins:
    gm, pm, _, wpc, wgc, _ = control.stability_margins(L, returnall=True)
    gm, pm = np.atleast_1d(gm).astype(float), np.atleast_1d(pm).astype(float)
    wpc, wgc = np.atleast_1d(wpc).astype(float), np.atleast_1d(wgc).astype(float)
    keep_g = np.isfinite(gm) & (wpc > MARGIN_FREQUENCY_FLOOR)
    keep_p = np.isfinite(pm) & (wgc > MARGIN_FREQUENCY_FLOOR)
    # the margin is the smallest one (closest to instability): gain in dB terms
    if np.any(keep_g):
        k = np.argmin(np.abs(np.log(gm[keep_g])))
        gain_margin, phase_crossover = float(gm[keep_g][k]), float(wpc[keep_g][k])
    else:
        gain_margin, phase_crossover = math.inf, math.nan
    if np.any(keep_p):
        k = np.argmin(pm[keep_p])
        phase_margin, gain_crossover = float(pm[keep_p][k]), float(wgc[keep_p][k])
    else:
        phase_margin, gain_crossover = math.inf, math.nan
    closed = control.feedback(L, 1)
    return LoopMargins(loop=L, gain_margin=gain_margin, phase_margin=phase_margin,
                       gain_crossover=gain_crossover, phase_crossover=phase_crossover,
                       closed_loop_poles=np.asarray(closed.poles()), time=time)


def loop_margins(plant: LinearComponent, user: LinearComponent, *,
                 signal: str = "v", force: str = "F", time: float = math.nan) -> LoopMargins:
    """Loop transfer function and margins of the user-walker loop.

    The loop is cut at the walker's speed: L(s) = -U(s) P(s) with P from the force
    ``force`` to the speed ``signal`` (the walker) and U from the speed to the force
    (the user), so that the closed loop is L / (1 + L) in the usual negative feedback
    convention.

    Parameters
    ----------
    plant, user : LinearComponent
    signal, force : str
        The names of the connecting variables.
    time : float, optional
        The operating point [s], for the record.
    """
    P = reduce_component(plant, (force,), (signal,)).to_control()
    U = reduce_component(user, (signal,), (force,)).to_control()
    L = control.minreal(-U * P, verbose=False)
    return _margins(L, time)


def run_loop_margins(run: Run, *, time: float | None = None) -> LoopMargins | None:
    """Check 2 on a run: None when the run's user is not a closed-loop model.

    The operating point is the sample nearest ``time`` [s] (default: the middle of the
    run).
    """
    if not _is_speed_user(run):
        return None
    t = run.time("walker")
    index = t.size // 2 if time is None else int(np.argmin(np.abs(t - time)))
    plant = walker_component(run, index)
    # only the speed channel matters: drop the integrators x, y, theta from P
    user = speed_user_component(run, index)
    return loop_margins(plant, user, time=float(t[index]))
