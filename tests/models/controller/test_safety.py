"""Tests of models/controller/safety.py: the passive braking laws against the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walkassist.models.controller.safety import SafetySettings, fallback_gains, guard_gains
from walkassist.models.slope import FlatSlope, LogisticSlope
from walkassist.models.walker.dynamics import WalkerParameters, integrate

P = WalkerParameters()
S = SafetySettings()
K_MAX = 2.0


def _alpha(slope, y):
    return math.atan(slope.derivatives(float(y))[1])


def _run(law, start, F, slope, t_end=12.0, h=0.01):
    """Walker states under ``law(state, F, alpha) -> (K_r, K_l)``, gains held per step."""
    state = tuple(start) + (0.0, 0.0)
    states, gains = [state], []
    for k in range(int(round(t_end / h))):
        f = F(k * h)
        K = law(state, f, _alpha(slope, state[1]))
        gains.append(K)
        state = integrate(state, h, f, K[0], K[1], P, slope)
        states.append(state)
    return np.array(states), np.array(gains)


def _fallback(state, F, alpha):
    _, _, theta, v, omega = state[:5]
    return fallback_gains(v, omega, theta, alpha, F, settings=S, params=P, K_max=K_MAX)


@pytest.mark.parametrize("slope, F", [
    (FlatSlope(), lambda t: 10.0 * (1.0 + 0.2 * math.sin(math.pi * t / 2.0))),
    (FlatSlope(), lambda t: 40.0),
    (LogisticSlope(-0.5, 2.0, 3.0), lambda t: 30.0),  # downhill with a strong push
], ids=["flat-10", "flat-40", "downhill-30"])
def test_fallback_brakes_to_the_safe_speed_comfortably(slope, F):
    s, K = _run(_fallback, (0.0, 0.0, math.pi / 2, 1.2, 0.0), F, slope)
    v = s[:, 3]
    assert np.all(K >= S.K_floor) and np.all(K <= K_MAX)  # passive, never released
    assert np.all(s[:, 6] == 0.0)  # no energy injected
    # the speed only decreases (to 1e-5 m/s per step: the slope angle is held over it)
    assert np.all(np.diff(v) <= 1e-5), np.max(np.diff(v))
    decel = -np.diff(v) / 0.01
    assert np.max(decel) <= S.a_brake * 1.02, np.max(decel)  # comfortable
    assert v[-1] == pytest.approx(S.v_safe, abs=0.01)
    # from 1.2 m/s to 0.3 m/s at 0.5 m/s^2 takes 1.8 s (plus the ramp)
    assert np.argmax(v < S.v_safe + S.band) * 0.01 < 2.1


def test_fallback_on_a_hill_too_steep_for_the_user_creeps_back_slowly():
    """16 N against up to 24.5 N of gravity: viscous brakes (tau = -K w, K <= K_max)
    cannot hold a standstill; the fallback stops the walker and lets it creep back at
    the speed where K_max balances the difference, about 1 cm/s."""
    s, K = _run(_fallback, (0.0, 0.0, math.pi / 2, 1.2, 0.0), lambda t: 16.0,
                LogisticSlope(0.2, 2.0, 3.0))
    assert np.all(K >= S.K_floor) and np.all(s[:, 6] == 0.0)
    assert np.max(s[200:, 3]) <= S.v_safe + 0.01
    assert -0.02 < s[-1, 3] < 0.0


def test_fallback_damps_the_turning_rate():
    s, K = _run(_fallback, (0.0, 0.0, math.pi / 2, 1.0, 0.4), lambda t: 10.0, FlatSlope(),
                t_end=4.0)
    assert abs(s[-1, 4]) < 0.01
    assert np.all(K >= S.K_floor)
    # the heading moves by about omega0 / heading_gain, not on and on
    assert abs(s[-1, 2] - math.pi / 2) < 0.4 / S.heading_gain * 1.3


def test_a_walker_at_rest_can_be_started_in_fallback():
    """Below the safe speed the push is let through (above the floor), up to v_safe."""
    s, K = _run(_fallback, (0.0, 0.0, math.pi / 2, 0.0, 0.0), lambda t: 10.0, FlatSlope(),
                t_end=6.0)
    assert s[-1, 3] == pytest.approx(S.v_safe, abs=0.01)
    assert np.all(K >= S.K_floor) and np.all(s[:, 3] <= S.v_safe + 1e-6)


def test_fallback_brakes_hard_without_a_speed_or_force():
    for v, F in ((math.nan, 10.0), (1.0, math.nan), (math.inf, 0.0)):
        assert fallback_gains(v, 0.0, 1.0, 0.0, F, settings=S, params=P, K_max=K_MAX) == (
            K_MAX, K_MAX)
    # unknown angles count as zero
    K = fallback_gains(1.0, math.nan, math.nan, math.nan, 10.0, settings=S, params=P,
                       K_max=K_MAX)
    assert K == fallback_gains(1.0, 0.0, 0.0, 0.0, 10.0, settings=S, params=P, K_max=K_MAX)


def test_fallback_brakes_a_wheel_that_rolls_backwards_with_k_max():
    K_r, K_l = fallback_gains(-0.2, 0.0, math.pi / 2, 0.1, 0.0, settings=S, params=P,
                              K_max=K_MAX)
    assert K_r == K_l == K_MAX


def test_guard_holds_the_speed_limit_downhill_with_a_strong_push():
    """Plan gains that let go (0) or even drive (-0.05): the guard keeps v <= v_max."""
    slope = LogisticSlope(-1.0, 1.0, 3.0)  # 0.25 of slope at y = 3 m: 60 N of gravity
    for plan_K in (0.0, -0.05):
        def law(state, F, alpha):
            _, _, theta, v, omega = state[:5]
            return guard_gains(plan_K, plan_K, v, omega, theta, alpha, F, settings=S,
                               params=P, K_max=K_MAX)
        s, K = _run(law, (0.0, 0.0, math.pi / 2, 1.0, 0.0), lambda t: 40.0, slope, t_end=8.0)
        assert np.max(s[:, 3]) <= S.v_max, np.max(s[:, 3])
        assert np.max(s[:, 3]) > S.v_max - 2 * S.band  # it did get there
        # without the guard the same push runs away
        s_free, _ = _run(lambda st, F, a: (plan_K, plan_K), (0.0, 0.0, math.pi / 2, 1.0, 0.0),
                         lambda t: 40.0, slope, t_end=8.0)
        assert np.max(s_free[:, 3]) > 2 * S.v_max


def test_guard_leaves_gains_alone_below_the_band():
    for v in (0.0, 1.0, S.v_max - 2.0 * S.band):
        assert guard_gains(0.1, -0.2, v, 0.1, 1.0, 0.05, 30.0, settings=S, params=P,
                           K_max=K_MAX) == (0.1, -0.2)
    K_r, K_l = guard_gains(0.1, -0.2, S.v_max, 0.0, math.pi / 2, 0.0, 30.0, settings=S,
                           params=P, K_max=K_MAX)
    assert K_r - 0.1 == pytest.approx(K_l + 0.2, abs=1e-15) and K_r > 0.1
    # at the limit the brakes absorb the push plus m a_brake: F_b = 2 K v / r^2
    assert (K_r + K_l) * S.v_max / P.r ** 2 == pytest.approx(30.0 + P.m * S.a_brake, rel=1e-12)
    # at v_max - band, the push alone (v' = 0); halfway below it, v' = a_brake / 2
    for v, v_dot in ((S.v_max - S.band, 0.0), (S.v_max - 1.5 * S.band, 0.5 * S.a_brake)):
        K_r, K_l = guard_gains(0.0, 0.0, v, 0.0, math.pi / 2, 0.0, 30.0, settings=S,
                               params=P, K_max=K_MAX)
        assert (K_r + K_l) * v / P.r ** 2 == pytest.approx(30.0 - P.m * v_dot, rel=1e-12)


def test_bad_settings_are_listed():
    problems = SafetySettings(v_max=0.2, v_safe=0.3, a_brake=0.0, K_floor=-1.0).problems()
    text = "\n".join(problems)
    assert "a_brake" in text and "K_floor" in text and "v_safe = 0.3 must not exceed" in text
