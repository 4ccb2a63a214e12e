"""Tests of models/controller/flatness.py: the flat map against the plant's equations."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from walkassist.models.controller.flatness import FlatBasis, boundary_derivatives
from walkassist.models.controller.planner import BoundaryState, PlanMode, plan_trajectory
from walkassist.models.slope import LogisticSlope
from walkassist.models.walker.dynamics import WalkerModel, WalkerParameters, derivatives

PARAMS = WalkerParameters()


def test_basis_boundary_values():
    H, M = FlatBasis(4).matrices(np.array([0.0, 1.0]))
    # quintic basis: derivative d at the ends picks boundary entry d (u = 0) / 3 + d (u = 1)
    for d in range(3):
        assert_allclose(H[d, 0], np.eye(6)[d], atol=1e-12)
        assert_allclose(H[d, 1], np.eye(6)[3 + d], atol=1e-12)
        assert_allclose(M[d], 0.0, atol=1e-12)
    assert np.all(np.abs(M[3]) > 1.0)  # third derivatives free at the ends


@pytest.mark.parametrize("model", list(WalkerModel))
@pytest.mark.parametrize("mode", [PlanMode.PASSIVE, PlanMode.ACTIVE])
def test_flat_map_matches_plant_on_slope(mode, model):
    """States from the flat map obey the plant's equations (eq. 12, or the corrected
    model) with the planned gains (finite differences)."""
    PARAMS = WalkerParameters(model=model)
    slope = LogisticSlope(0.2, 2.0, 3.0)
    _, dz_goal, _, _ = slope.derivatives(6.0)
    start = BoundaryState(0.0, 0.0, math.pi / 2, 1.0, 0.0)
    goal = BoundaryState(6.0, 6.0, math.pi / 2, 1.0, 0.0)
    plan = plan_trajectory(start, goal, F=16.0, slope=slope, params=PARAMS, mode=mode)
    h = 1e-4
    t = np.linspace(0.05, plan.tf - 0.05, 41)
    tr, trp, trm = plan.sample(t), plan.sample(t + h), plan.sample(t - h)
    fd = lambda a, b: (a - b) / (2 * h)
    theta = np.unwrap(tr.theta)
    dtheta = np.angle(np.exp(1j * (trp.theta - trm.theta))) / (2 * h)
    K_r, K_l = plan.gains(t)
    for i in range(t.size):
        state = (tr.x[i], tr.y[i], theta[i], tr.v[i], tr.omega[i], 0.0, 0.0)
        d = derivatives(state, 16.0, K_r[i], K_l[i], PARAMS, slope)
        assert_allclose(fd(trp.x[i], trm.x[i]), d[0], atol=1e-6)
        assert_allclose(fd(trp.y[i], trm.y[i]), d[1], atol=1e-6)
        assert_allclose(dtheta[i], d[2], atol=1e-6)
        assert_allclose(fd(trp.v[i], trm.v[i]), d[3], atol=1e-5)
        assert_allclose(fd(trp.omega[i], trm.omega[i]), d[4], atol=1e-5)
        # and the map's own rates agree with the plant
        assert_allclose(tr.v_dot[i], d[3], atol=1e-9)
        assert_allclose(tr.omega_dot[i], d[4], atol=1e-9)


def test_boundary_derivatives_on_slope():
    """eq. 21: y2'' from the map equals the time derivative of v sin(theta) cos(alpha)."""
    slope = LogisticSlope(0.2, 2.0, 3.0)
    y, theta, v, omega, v_dot = 2.7, 1.1, 0.9, 0.3, -0.2
    _, dz, d2z, _ = slope.derivatives(y)
    (_, x_d, x_dd), (_, y_d, y_dd) = boundary_derivatives(
        0.0, y, math.cos(theta), math.sin(theta), v, omega, v_dot, dz, d2z)
    h = 1e-6

    def y_dot_at(tau):
        th, vv = theta + omega * tau, v + v_dot * tau
        yy = y + y_d * tau
        _, dzz, _, _ = slope.derivatives(yy)
        return vv * math.sin(th) / math.sqrt(1.0 + dzz * dzz)

    assert_allclose(y_d, y_dot_at(0.0), atol=1e-12)
    assert_allclose(y_dd, (y_dot_at(h) - y_dot_at(-h)) / (2 * h), atol=1e-6)
    assert_allclose(x_dd, v_dot * math.cos(theta) - v * math.sin(theta) * omega, atol=1e-12)


def test_mode_basis_is_well_conditioned():
    """Normalised time: the basis does not depend on tf and stays well conditioned."""
    u = np.linspace(0.0, 1.0, 200)
    _, M = FlatBasis(6).matrices(u)
    assert np.linalg.cond(M[0]) < 1e3
    assert 0.5 < np.max(np.abs(M[0])) < 2.0
    # the paper's t^(i+3) (t - tf)^3 at tf = 10 s, for comparison
    t = 10.0 * u
    paper = np.stack([t ** (i + 3) * (t - 10.0) ** 3 for i in range(1, 7)], axis=1)
    assert np.max(np.abs(paper)) > 1e9


def test_gains_regular_at_a_wheel_at_rest():
    from walkassist.models.controller.flatness import FlatTrajectory
    z = np.zeros(3)
    tr = FlatTrajectory(x=z, y=z, theta_cos=z + 1, theta_sin=z, v=z + 0.4, v_dot=z,
                        omega=z + 1.0, omega_dot=z, alpha_sin=z, alpha_dot=z,
                        tau_r=np.array([-1.0, -1.0, -1.0]), tau_l=np.array([0.0, 1e-3, -1e-3]),
                        w_r=z + 10.0, w_l=np.array([0.0, 0.0, 1e-12]))
    K_r, K_l = tr.gains(2.0)
    assert np.all(np.isfinite(K_l)) and np.all(np.abs(K_l) <= 2.0)
    assert K_l[0] == 0.0 and K_r[0] == pytest.approx(0.1)


def test_heading_at_plus_minus_half_pi_is_regular():
    """Start and goal heading exactly pi/2 and -pi/2 (x' = 0 there): finite states."""
    from walkassist.models.slope import FlatSlope
    start = BoundaryState(0.0, 0.0, -math.pi / 2, 1.0, 0.0)
    goal = BoundaryState(1.0, -6.0, -math.pi / 2, 1.0, 0.0)
    plan = plan_trajectory(start, goal, F=10.0, slope=FlatSlope(), params=PARAMS,
                           mode=PlanMode.PASSIVE)
    tr = plan.sample(np.linspace(0.0, plan.tf, 501))
    assert np.all(np.isfinite(tr.omega)) and np.all(np.isfinite(tr.tau_r))
    assert tr.theta[0] == pytest.approx(-math.pi / 2, abs=1e-9)
