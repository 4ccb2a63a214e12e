"""The walker plant (models/walker/dynamics.py) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walkassist.errors import ParameterError
from walkassist.models.slope import FlatSlope, LogisticSlope, PiecewiseCubicSlope
from walkassist.models.walker import dynamics
from walkassist.models.walker.dynamics import WalkerModel, WalkerParameters

P = WalkerParameters()
FLAT = FlatSlope()
HILL = LogisticSlope(0.2, 2.0, 3.0)


def _run(state, inputs, t_end, h, params=P, slope=FLAT, **kw):
    """States at every communication point, inputs(t) -> (F, K_r, K_l) held per step."""
    out = [tuple(state)]
    n = int(round(t_end / h))
    for k in range(n):
        F, K_r, K_l = inputs(k * h)
        state = dynamics.integrate(state, h, F, K_r, K_l, params, slope, **kw)
        out.append(state)
    return np.array(out)


def _energy(s, params=P, slope=HILL):
    """Kinetic plus potential energy of the rigid body [J]; s: (n, 7)."""
    return np.array([dynamics.mechanical_energy(tuple(row), params, slope) for row in s])


@pytest.mark.parametrize("F, v", [(10.0, 1.0), (16.0, 1.2), (6.0, 0.5)])
def test_steady_straight_walking_needs_the_closed_form_gain(F, v):
    K = F * P.r ** 2 / v  # K_r + K_l, split evenly
    s = _run((0.0, 0.0, math.pi / 2, v, 0.0, 0.0, 0.0), lambda t: (F, K / 2, K / 2), 10.0, 0.1)
    np.testing.assert_allclose(s[:, 3], v, atol=1e-10)
    np.testing.assert_allclose(s[:, 4], 0.0, atol=1e-12)
    np.testing.assert_allclose(s[-1, :3], [0.0, 10.0 * v, math.pi / 2], atol=1e-9)
    # all the push is dissipated by the brakes: E_dissipated = F * distance
    assert s[-1, 5] == pytest.approx(F * 10.0 * v, rel=1e-9)
    # a gain 10 % off the closed form does not hold the speed
    s_off = _run((0.0, 0.0, math.pi / 2, v, 0.0, 0.0, 0.0),
                 lambda t: (F, 0.55 * K, 0.55 * K), 10.0, 0.1)
    assert s_off[-1, 3] < 0.95 * v


def test_unequal_gains_turn_towards_the_stronger_brake():
    base = (0.0, 0.0, math.pi / 2, 1.0, 0.0, 0.0, 0.0)
    right = _run(base, lambda t: (10.0, 0.05, 0.01), 2.0, 0.1)
    left = _run(base, lambda t: (10.0, 0.01, 0.05), 2.0, 0.1)
    assert right[-1, 4] < 0.0 and right[-1, 2] < math.pi / 2 and right[-1, 0] > 0.0  # right
    assert left[-1, 4] > 0.0 and left[-1, 2] > math.pi / 2 and left[-1, 0] < 0.0  # left
    # mirror symmetry of the flat ground
    np.testing.assert_allclose(right[:, 2] - math.pi / 2, -(left[:, 2] - math.pi / 2), atol=1e-12)
    # initial yaw acceleration of eq. 12: b (tau_r - tau_l) / (I33 r), tau = -K (v +- b w)/r
    w = 1.0 / P.r
    omega_dot0 = P.b * (-0.05 * w + 0.01 * w) / (P.I33 * P.r)
    tiny = _run(base, lambda t: (10.0, 0.05, 0.01), 1e-4, 1e-4)
    assert tiny[-1, 4] / 1e-4 == pytest.approx(omega_dot0, rel=1e-3)


@pytest.mark.parametrize("slope, theta, gains", [
    (FLAT, math.pi / 2, lambda t: (0.0, 0.04 + 0.03 * math.sin(t), 0.02 + 0.02 * math.cos(3 * t))),
    (FLAT, 0.3, lambda t: (0.0, 0.0, 0.08)),
    (HILL, math.pi / 2, lambda t: (0.0, 0.01, 0.01)),
    (HILL, math.pi / 2, lambda t: (0.0, 0.0, 0.0)),
])
def test_without_push_and_with_brakes_the_energy_never_rises(slope, theta, gains):
    s = _run((0.0, 2.0, theta, 1.5, 0.2 if slope is FLAT else 0.0, 0.0, 0.0), gains, 8.0, 0.01,
             slope=slope)
    E = _energy(s, slope=slope)
    assert np.all(np.diff(E) <= 1e-9), np.max(np.diff(E))
    assert np.all(s[:, 6] == 0.0)  # braking never injects energy
    # energy balance: what was lost went into the brakes
    assert E[0] - E[-1] == pytest.approx(s[-1, 5], rel=1e-6, abs=1e-9)


def test_on_the_slope_without_push_or_brakes_it_rolls_back():
    start = (0.0, 3.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0)  # steepest point, at rest, facing uphill
    s = _run(start, lambda t: (0.0, 0.0, 0.0), 3.0, 0.1, slope=HILL)
    assert s[-1, 1] < 3.0 - 0.5 and s[-1, 3] < -0.5
    assert np.all(np.diff(s[:, 1]) <= 0.0)
    # closed form at the start: v' = -g sin(alpha), tan(alpha) = h k / 4 = 0.1
    a0 = -P.g * math.sin(math.atan(0.1))
    tiny = _run(start, lambda t: (0.0, 0.0, 0.0), 1e-3, 1e-3, slope=HILL)
    assert tiny[-1, 3] / 1e-3 == pytest.approx(a0, rel=1e-4)
    # the gravity output agrees: F_g = m g sin(theta) sin(alpha)
    w = dynamics.wheel_outputs(start, 0.0, 0.0, P, HILL)
    assert w.F_g == pytest.approx(-P.m * a0, rel=1e-12)


def test_braking_torque_saturates_at_tau_max():
    params = WalkerParameters(tau_max=2.0)
    v0 = 1.5
    s = _run((0.0, 0.0, math.pi / 2, v0, 0.0, 0.0, 0.0), lambda t: (0.0, 50.0, 50.0), 0.5, 0.01,
             params=params)
    # saturated on both wheels: v' = -2 tau_max / (m r) exactly, while v > 0
    t = np.arange(len(s)) * 0.01
    np.testing.assert_allclose(s[:, 3], v0 - 2 * 2.0 / (params.m * params.r) * t, atol=1e-9)
    w = dynamics.wheel_outputs(s[-1], 50.0, 50.0, params, FLAT)
    assert w.tau_r == -2.0 and w.tau_l == -2.0
    assert dynamics.brake_torque(-50.0, 10.0, 2.0) == 2.0  # driving saturates too
    assert dynamics.brake_torque(0.01, 10.0, 2.0) == pytest.approx(-0.1)


@pytest.mark.parametrize("slope, model, tol", [
    (FLAT, WalkerModel.CORRECTED, 1e-8), (HILL, WalkerModel.CORRECTED, 1e-8),
    (HILL, WalkerModel.PAPER, 1e-8),
    (PiecewiseCubicSlope.from_text("0 0; 1 0.05; 2 0.2; 3 0.25; 5 0.1"), WalkerModel.PAPER,
     1e-8),
    # the corrected model needs d3z (z third derivative), piecewise constant in a C2 spline: RK4 loses its
    # order at every knot the walker crosses
    (PiecewiseCubicSlope.from_text("0 0; 1 0.05; 2 0.2; 3 0.25; 5 0.1"),
     WalkerModel.CORRECTED, 1e-3),
], ids=["flat", "hill", "hill-paper", "table-paper", "table"])
def test_a_communication_step_of_0_1_s_agrees_with_a_fine_reference(slope, model, tol):
    """RK4 with sub-steps <= 2 ms: a 0.1 s step is as good as 1e-4 s sub-steps."""
    params = WalkerParameters(model=model)
    def inputs(t):
        return (12.0 + 4.0 * math.sin(2.0 * t), 0.03 + 0.02 * math.sin(0.7 * t),
                0.02 + 0.02 * math.cos(0.9 * t) - 0.01)
    start = (0.0, 0.5, 1.2, 1.0, 0.1, 0.0, 0.0)
    coarse = _run(start, inputs, 10.0, 0.1, params=params, slope=slope)
    fine = _run(start, inputs, 10.0, 0.1, params=params, slope=slope, max_substep=1e-4)
    err = np.max(np.abs(coarse[:, :2] - fine[:, :2]))
    assert err < tol, err  # far below 1e-6 m (but for the table's knots)
    assert np.max(np.abs(coarse[:, 2:5] - fine[:, 2:5])) < tol


def test_the_integrator_is_fourth_order():
    """With sub-steps large enough to see the error, halving them divides it by ~16."""
    def inputs(t):
        return (14.0, 0.03, 0.01)
    start = (0.0, 2.0, 1.3, 1.2, 0.3, 0.0, 0.0)
    ref = _run(start, inputs, 4.0, 0.2, slope=HILL, max_substep=1e-4)
    e = [np.max(np.abs(_run(start, inputs, 4.0, 0.2, slope=HILL, max_substep=h)[:, :5] - ref[:, :5]))
         for h in (0.2, 0.1)]
    assert 10.0 < e[0] / e[1] < 24.0, e


def test_non_physical_parameters_are_refused_naming_them():
    for name, value in (("m", 0.0), ("r", -1.0), ("b", 0.0), ("tau_max", -0.5),
                        ("I33", float("nan"))):
        with pytest.raises(ParameterError) as info:
            WalkerParameters(**{name: value}).validate()
        assert info.value.variable == name and name in str(info.value)


@pytest.mark.parametrize("slope", [FLAT, HILL, PiecewiseCubicSlope.from_text("0 0; 2 0.3; 4 0.1")])
@pytest.mark.parametrize("model", list(WalkerModel))
def test_the_fast_step_rhs_is_eq_12(slope, model):
    """integrate() uses a constant-folded copy of derivatives(): the same numbers."""
    rng = np.random.default_rng(7)
    params = WalkerParameters(tau_max=1.5, model=model)
    for _ in range(200):
        x, y, th, v, om = rng.uniform([-5, -2, -4, -2, -2], [5, 6, 4, 2, 2])
        F, K_r, K_l = rng.uniform([-5, -0.2, -0.2], [30, 0.3, 0.3])
        ref = dynamics.derivatives((x, y, th, v, om, 0.0, 0.0), F, K_r, K_l, params, slope)
        fast = dynamics._step_rhs(F, K_r, K_l, params, slope)(float(y), th, v, om)
        np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)


# -- the corrected model (eq. 11 erratum, docs/plant.md) ------------------------------

CURVED = LogisticSlope(0.4, 2.0, 3.0)


@pytest.mark.parametrize("theta, omega", [(1.2, 0.4), (0.5, -0.6), (2.6, 0.3)])
def test_the_corrected_model_conserves_energy_turning_on_a_curved_slope(theta, omega):
    """F = tau = 0, turning across the hill: the energy of the rigid body is constant to
    1e-9 J with the corrected model; the paper's printed eq. 11 drifts by millijoules."""
    start = (0.0, 1.5, theta, 1.5, omega, 0.0, 0.0)
    free = lambda t: (0.0, 0.0, 0.0)  # noqa: E731
    s = _run(start, free, 6.0, 0.01, slope=CURVED, max_substep=1e-3)
    assert np.ptp(s[:, 1]) > 1.0 and np.ptp(s[:, 2]) > 0.5  # across the curve, turning
    E = _energy(s, slope=CURVED)
    assert np.max(np.abs(E - E[0])) < 1e-9, np.max(np.abs(E - E[0]))
    paper = _run(start, free, 6.0, 0.01, params=WalkerParameters(model=WalkerModel.PAPER),
                 slope=CURVED, max_substep=1e-3)
    assert np.max(np.abs(_energy(paper, slope=CURVED) - E[0])) > 1e-4


def test_the_corrected_model_satisfies_the_lagrange_equations():
    """Finite differences of the Lagrangian along a trajectory: with q = (x, y, theta),
    d/dt dT/dtheta' - dT/dtheta = b (tau_r - tau_l) / r (the issue's eq. 11) and the
    power balance dE/dt = (F + (tau_r + tau_l) / r) v + b (tau_r - tau_l) / r omega."""
    params = P
    start = (0.0, 2.0, 1.1, 1.2, 0.5, 0.0, 0.0)
    F, K_r, K_l = 9.0, 0.03, 0.012
    h = 1e-4
    s = _run(start, lambda t: (F, K_r, K_l), 0.2, h, slope=CURVED)
    E = _energy(s, slope=CURVED)
    w = [dynamics.wheel_outputs(tuple(row), K_r, K_l, params, CURVED) for row in s]
    tau_r = np.array([o.tau_r for o in w])
    tau_l = np.array([o.tau_l for o in w])
    power = ((F + (tau_r + tau_l) / params.r) * s[:, 3]
             + params.b * (tau_r - tau_l) / params.r * s[:, 4])
    np.testing.assert_allclose(np.gradient(E, h)[2:-2], power[2:-2], rtol=0.0, atol=1e-6)
    # eq. 11 corrected: I33 omega' + I13 cos(theta) alpha'' + alpha'^2 cos sin (I11 - I22)
    alpha_dot = np.array([o.alpha_dot for o in w])
    alpha_ddot = np.gradient(alpha_dot, h)
    omega_dot = np.gradient(s[:, 4], h)
    c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
    lhs = (params.I33 * omega_dot + params.I13 * c * alpha_ddot
           + alpha_dot ** 2 * c * sn * (params.I11 - params.I22))
    np.testing.assert_allclose(lhs[2:-2], (params.b * (tau_r - tau_l) / params.r)[2:-2],
                               rtol=0.0, atol=1e-6)


def test_the_paper_model_reproduces_the_numbers_before_the_erratum():
    """WalkerModel.PAPER is the printed eq. 12 of before, to the last digit: the state
    after 10 s across the hill with varying push, recorded with the code before the
    corrected model existed."""
    params = WalkerParameters(model=WalkerModel.PAPER)
    s = _run((0.0, 1.5, 1.3, 1.2, 0.2, 0.0, 0.0),
             lambda t: (14.0 + 2.0 * math.sin(t), 0.03, 0.02), 10.0, 0.1, params=params,
             slope=HILL)
    np.testing.assert_allclose(s[-1], [2.3175209742936116, 4.43315641739212,
                                       0.20964328758847903, 0.8836336515783756,
                                       -0.2568676422013182, 25.343086071235955, 0.0],
                               rtol=1e-13, atol=1e-13)
    corrected = _run((0.0, 1.5, 1.3, 1.2, 0.2, 0.0, 0.0),
                     lambda t: (14.0 + 2.0 * math.sin(t), 0.03, 0.02), 10.0, 0.1, slope=HILL)
    shift = np.hypot(*(corrected[-1, :2] - s[-1, :2]))
    print(f"corrected vs paper model after 10 s on the hill: {shift * 100:.2f} cm")
    assert 1e-4 < shift < 0.05


def test_an_unknown_model_is_refused():
    with pytest.raises(ParameterError) as info:
        WalkerParameters(model="newton").validate()
    assert info.value.variable == "model" and "'paper', 'corrected'" in str(info.value)
