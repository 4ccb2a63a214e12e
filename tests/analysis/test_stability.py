"""Stability checks against systems with known poles, margins and spectral radii."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from walkassist.analysis import stability as st
from walkassist.recording.reader import load_run

from recordings import SPEED_USER, WALKER, speed_user_run, straight_run, write_recording


def test_walker_under_a_known_gain_has_the_known_poles(straight_mcap):
    # flat, straight, K_r = K_l = K: v' = F/m - 2K v/(m r^2), omega' = -2K b^2 omega/(I33 r^2)
    res = st.plant_stability(load_run(straight_mcap))
    m, r, b, I33 = WALKER["m"], WALKER["r"], WALKER["b"], WALKER["I33"]
    K = 0.5 * 10.0 * r ** 2 / 1.0
    expected = sorted([-2 * K / (m * r ** 2), -2 * K * b ** 2 / (I33 * r ** 2)])
    assert_allclose(res.speed_poles.real, np.tile(expected, (res.time.size, 1)), atol=1e-6)
    assert_allclose(res.speed_poles.imag, 0.0, atol=1e-6)
    # the kinematic states x and theta integrate: two poles at 0
    assert_allclose(np.sort(np.abs(res.poles), axis=1)[:, :3], 0.0, atol=1e-6)
    assert res.ok
    assert [s.mode for s in res.segments] == [0, 4]
    assert_allclose(res.motor_power[:-1], -10.0, atol=1e-9)


def test_active_segment_with_driving_gains_is_flagged(active_mcap):
    res = st.plant_stability(load_run(active_mcap))
    modes = [s.mode for s in res.segments]
    assert modes == [0, 2, 0, 4]
    active = res.segments[1]
    assert (active.t_start, active.t_end) == (2.0, 3.0)
    assert not active.ok and "FLAGGED" in active.reason
    # eq. 16: A K for the (v, omega) block at omega = 0, K_r = -4/w, K_l = -1/w
    m, r, b, I33 = WALKER["m"], WALKER["r"], WALKER["b"], WALKER["I33"]
    w = 1.2 / r
    K_r, K_l = -4.0 / w, -1.0 / w
    A = np.array([[-(K_r + K_l) / (m * r ** 2), -b * (K_r - K_l) / (m * r ** 2)],
                  [-b * (K_r - K_l) / (I33 * r ** 2), -b ** 2 * (K_r + K_l) / (I33 * r ** 2)]])
    assert_allclose(active.max_speed_pole_real, np.max(np.linalg.eigvals(A).real), atol=1e-6)
    assert res.segments[0].ok and res.segments[2].ok
    assert active.max_motor_power == pytest.approx(80.0)


def test_first_order_plant_under_a_known_gain_margins():
    # L(s) = k / (m s + c): gain margin infinite, phase margin 180 - atan(w_c m / c)
    m, c, k = 25.0, 2.0, 30.0
    plant = st.LinearComponent("walker", ("F",), ("v",), np.array([[-c / m]]),
                               np.array([[1.0 / m]]), np.array([[1.0]]), np.zeros((1, 1)))
    user = st.LinearComponent("human", ("v",), ("F",), np.zeros((0, 0)), np.zeros((0, 1)),
                              np.zeros((1, 0)), np.array([[-k]]))
    res = st.loop_margins(plant, user)
    w_c = math.sqrt(k ** 2 - c ** 2) / m
    assert_allclose(res.gain_crossover, w_c, rtol=1e-6)
    assert_allclose(res.phase_margin, 180.0 - math.degrees(math.atan2(w_c * m, c)), atol=1e-6)
    assert math.isinf(res.gain_margin)
    assert_allclose(res.closed_loop_poles, [-(c + k) / m], atol=1e-6)
    assert res.stable


def _pair(a, k):
    # x1' = -a x1 + q, p = -k x1;  x2' = -a x2 + p, q = k x2
    one = st.LinearComponent("one", ("q",), ("p",), np.array([[-a]]), np.array([[1.0]]),
                             np.array([[-k]]), np.zeros((1, 1)))
    two = st.LinearComponent("two", ("p",), ("q",), np.array([[-a]]), np.array([[1.0]]),
                             np.array([[k]]), np.zeros((1, 1)))
    return [one, two]


@pytest.mark.parametrize("a, k, h", [(1.0, 3.0, 0.1), (1.0, 3.0, 0.5), (0.5, 10.0, 0.05),
                                     (2.0, 2.5, 1.0)])
def test_coupled_pair_known_spectral_radius(a, k, h):
    phi, gam = math.exp(-a * h), (1.0 - math.exp(-a * h)) / a
    jacobi = st.spectral_radius(st.coupled_map(_pair(a, k), h, st.Algorithm.JACOBI))
    assert_allclose(jacobi, math.hypot(phi, gam * k), atol=1e-6)
    # Gauss-Seidel, "one" first: det = phi^2, trace = 2 phi - (gam k)^2
    gs = st.spectral_radius(st.coupled_map(_pair(a, k), h, st.Algorithm.GAUSS_SEIDEL,
                                           order=("one", "two")))
    roots = np.roots([1.0, -(2 * phi - (gam * k) ** 2), phi ** 2])
    assert_allclose(gs, np.max(np.abs(roots)), atol=1e-6)


@pytest.mark.parametrize("a, k", [(1.0, 3.0), (0.5, 10.0), (2.0, 2.5)])
def test_largest_stable_step_of_the_jacobi_pair(a, k):
    # rho^2 = q^2 + c (1 - q)^2 = 1 with q = exp(-a H), c = (k/a)^2  ->  q = (c-1)/(c+1)
    c = (k / a) ** 2
    expected = -math.log((c - 1.0) / (c + 1.0)) / a
    h = st.largest_stable_step(_pair(a, k), st.Algorithm.JACOBI, rtol=1e-12)
    assert_allclose(h, expected, atol=1e-6)
    assert st.spectral_radius(st.coupled_map(_pair(a, k), 1.01 * h)) > 1.0


def test_pair_below_the_critical_gain_is_stable_at_every_step():
    assert math.isinf(st.largest_stable_step(_pair(1.0, 0.9), st.Algorithm.JACOBI))


def test_coupling_check_on_a_synthetic_run(straight_mcap):
    res = st.coupling_stability(load_run(straight_mcap), n_points=3)
    assert res.algorithm is st.Algorithm.GAUSS_SEIDEL
    assert_allclose(res.step_size, 0.1, atol=1e-12)
    # walker alone (open-loop user, controller a held source): the map is exp(A H)
    assert_allclose(res.rho, res.rho_exact, atol=1e-9)
    assert res.ok


def test_the_runs_algorithm_comes_from_the_recorded_command_line(tmp_path):
    import json


    argv = ["walkassist", "run", "--scenario", "paper-flat-10", "--algorithm", "jacobi"]
    path = write_recording(tmp_path / "j.mcap", straight_run(t_end=1.0), metadata={
        "walkassist.provenance": {"command_line": json.dumps(argv)}})
    res = st.coupling_stability(load_run(path), n_points=1)
    assert res.algorithm is st.Algorithm.JACOBI


def test_the_recorded_algorithm_comes_before_the_command_line(tmp_path):
    import json

    # a system whose own algorithm is Jacobi, run without --algorithm, and the reverse
    for recorded, argv in (("jacobi", ["walkassist", "run", "jacobi-system.ssp"]),
                           ("gauss-seidel", ["walkassist", "run", "--algorithm", "jacobi"])):
        path = write_recording(tmp_path / f"{recorded}.mcap", straight_run(t_end=1.0),
                               metadata={"walkassist.provenance": {
                                   "algorithm": recorded, "command_line": json.dumps(argv)}})
        res = st.coupling_stability(load_run(path), n_points=1)
        assert res.algorithm is st.Algorithm(recorded)


def _speed_user_maps(h, p):
    """The macro-step maps of (v, q, F), Gauss-Seidel (walker first) and Jacobi, in
    closed form. Walker seen from F to v: v' = -a v + F / m with a = 2 K / (m r^2) =
    F / (m v); user: q' = -v, F' = (K_i q - K_p v - F) / T_m (deviations)."""
    m, a = WALKER["m"], 10.0 / (WALKER["m"] * 1.0)
    K_p, K_i, T = p["K_p"], p["K_i"], p["T_m"]
    phi, gam = math.exp(-a * h), (1.0 - math.exp(-a * h)) / (a * m)
    E = math.exp(-h / T)
    Phi = np.array([[1.0, 0.0], [K_i * (1.0 - E), E]])
    Gam = np.array([-h, -K_i * h + (K_i * T - K_p) * (1.0 - E)])
    walker_row = np.array([phi, 0.0, gam])  # reads F at t_n
    jacobi = np.vstack([walker_row, np.column_stack([Gam, Phi])])  # the user reads v(t_n)
    gs = np.vstack([walker_row, np.outer(Gam, walker_row)  # the user reads v(t_n+1)
                    + np.column_stack([np.zeros(2), Phi])])
    return gs, jacobi


def _rho(matrix):
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


def test_coupling_check_with_the_speed_user_against_the_closed_form(tmp_path):
    rows, metadata = speed_user_run()
    path = write_recording(tmp_path / "r.mcap", rows, metadata=metadata)
    p = SPEED_USER
    res = st.coupling_stability(load_run(path), n_points=3)
    h = 0.1
    gs, jacobi = _speed_user_maps(h, p)
    assert_allclose(res.rho, _rho(gs), atol=1e-6)
    assert_allclose(res.rho_other, _rho(jacobi), atol=1e-6)
    assert abs(_rho(gs) - _rho(jacobi)) > 1e-4  # the two algorithms are told apart
    # exact: det(s I - A_cl) = s^3 + (a + 1/T) s^2 + (a + K_p / m) s / T + K_i / (m T)
    m, a, T = WALKER["m"], 10.0 / WALKER["m"], p["T_m"]
    poles = np.roots([1.0, a + 1.0 / T, (a + p["K_p"] / m) / T, p["K_i"] / (m * T)])
    assert_allclose(res.rho_exact, math.exp(np.max(poles.real) * h), atol=1e-6)
    # the largest stable step: where the closed-form map's radius crosses 1
    H = res.max_stable_step[0]
    assert_allclose(res.max_stable_step, H, rtol=1e-9)
    assert _rho(_speed_user_maps(0.999 * H, p)[0]) <= 1.0 < _rho(_speed_user_maps(1.001 * H, p)[0])
    assert res.ok and any("3 coupled states" in n for n in res.notes)
    assert "Gauss-Seidel in the recorded stepping order: walker, human, controller" in res.notes
