"""Tests of models/controller/mpc.py: the paper's four closed loops and bad input."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from walkassist.errors import ParameterError
from walkassist.models.controller.closed_loop import PAPER_CASES, PaperCase, run_closed_loop
from walkassist.models.controller.mpc import (N_PREVIEW, ControllerMode, ControllerSettings,
                                              Goal, Measurement, MPCController, _unwrap)

GOAL = Goal(6.0, 6.0, math.pi / 2, 1.0)
START = Measurement(0.0, 0.0, math.pi / 2, 1.0, 0.0, 0.0, 0.0, 10.0)


@pytest.mark.parametrize("case", PAPER_CASES, ids=[c.name for c in PAPER_CASES])
def test_paper_case_reaches_goal(case, record_property):
    res = run_closed_loop(case)
    dist, dtheta = res.final_error(GOAL)
    record_property("mode_time", res.mode_time)
    print(f"{case.name}: t = {res.time[-1]:.2f} s, error {dist * 100:.2f} cm "
          f"{math.degrees(dtheta):.2f} deg, time in modes {res.mode_time}")
    assert res.done
    assert dist < 0.05
    assert dtheta < math.radians(2.0)
    assert np.all(np.isfinite(res.K_r)) and np.all(np.isfinite(res.K_l))
    assert np.all(res.mode != int(ControllerMode.FALLBACK))
    # passive phases never drive the wheels
    passive = res.mode <= int(ControllerMode.PASSIVE_FREE_HEADING)
    assert np.all(res.K_r[passive] >= 0.0) and np.all(res.K_l[passive] >= 0.0)
    assert sum(res.mode_time.values()) == pytest.approx(res.time[-1], abs=1e-9)


def test_cascade_goes_active_on_a_steep_hill():
    """h = 0.5 m with f_m = 4 N: gravity beats the user, passive alone cannot keep going."""
    res = run_closed_loop(PaperCase("steep-4", 4.0, hill_height=0.5))
    dist, dtheta = res.final_error(GOAL)
    print(f"steep-4: error {dist * 100:.2f} cm {math.degrees(dtheta):.2f} deg, "
          f"time in modes {res.mode_time}")
    assert res.done and dist < 0.05 and dtheta < math.radians(2.0)
    assert res.mode_time["active"] > 1.0
    active = res.mode == int(ControllerMode.ACTIVE)
    assert np.min(np.minimum(res.K_r[active], res.K_l[active])) < 0.0  # really drives
    assert res.state[-1, 6] > 1.0  # energy injected [J]


@pytest.mark.parametrize("kwargs, variable", [
    (dict(period=0.0), "period"),
    (dict(period=-0.1), "period"),
    (dict(period=math.nan), "period"),
    (dict(goal=Goal(math.nan, 6.0)), "goal_x"),
    (dict(goal=Goal(v=0.0)), "goal_v"),
    (dict(compute_latency=-1.0), "compute_latency"),
])
def test_bad_parameters_raise_at_construction(kwargs, variable):
    with pytest.raises(ParameterError) as err:
        MPCController(ControllerSettings(**kwargs))
    assert err.value.variable == variable
    assert err.value.component == "controller"


def test_all_bad_parameters_reported_together():
    with pytest.raises(ParameterError) as err:
        MPCController(ControllerSettings(period=0.0, compute_latency=-1.0, goal=Goal(v=-1.0)))
    assert len(err.value.problems) == 3


def _assert_safe(out, K_max=2.0):
    assert math.isfinite(out.K_r) and math.isfinite(out.K_l)
    assert abs(out.K_r) <= K_max and abs(out.K_l) <= K_max


def test_nan_measurement_falls_back_and_recovers():
    ctrl = MPCController(ControllerSettings(goal=GOAL))
    out = ctrl.step(0.0, START)
    assert out.mode == ControllerMode.PASSIVE
    bad = Measurement(0.01, 0.1, math.pi / 2, math.nan, 0.0, 0.0, 0.0, 10.0)
    out = ctrl.step(0.1, bad)
    assert out.mode == ControllerMode.FALLBACK
    _assert_safe(out)
    assert out.K_r >= 0.0 and out.K_l >= 0.0
    events = ctrl.pop_events()
    assert any("non-finite measurement v" in e.message for e in events)
    assert out.fallback_count == 1
    good = Measurement(0.0, 0.2, math.pi / 2, 1.0, 0.0, 0.0, 0.0, 10.0)
    out = ctrl.step(0.2, good)
    assert out.mode == ControllerMode.PASSIVE
    assert any("recovered" in e.message for e in ctrl.pop_events())


@pytest.mark.parametrize("goal", [Goal(0.0, -3.0, math.pi / 2), Goal(0.2, 0.3, 0.0)],
                         ids=["behind", "too-close"])
def test_unreachable_goal_gives_fallback_with_reason(goal):
    ctrl = MPCController(ControllerSettings(goal=goal))
    out = ctrl.step(0.0, START)
    assert out.mode == ControllerMode.FALLBACK
    _assert_safe(out)
    (event,) = ctrl.pop_events()
    assert event.level == "warning" and "no feasible plan in any mode" in event.message
    assert out.replan_count == 1 and out.fallback_count == 1


def test_compute_latency_delays_new_plan():
    ctrl = MPCController(ControllerSettings(goal=GOAL, period=0.1, compute_latency=0.05))
    ctrl.step(0.0, START)
    first = ctrl.plan
    assert first is not None  # nothing to wait for: the first plan applies at once
    tr = first.sample(0.1)
    meas = Measurement(float(tr.x[0]), float(tr.y[0]), float(tr.theta[0]), float(tr.v[0]),
                       float(tr.omega[0]), 0.0, 0.0, 10.0)
    ctrl.step(0.1, meas)
    assert ctrl.plan is first
    ctrl.step(0.14, meas)
    assert ctrl.plan is first
    ctrl.step(0.15, meas)
    assert ctrl.plan is not first


def test_outputs_between_replans_follow_plan():
    ctrl = MPCController(ControllerSettings(goal=GOAL, period=0.2))
    ctrl.step(0.0, START)
    plan = ctrl.plan
    out = ctrl.step(0.05, START, output_time=0.06)
    K_r, K_l = plan.gains(0.06)
    assert out.K_r == pytest.approx(float(K_r[0]), abs=1e-12)
    assert out.K_l == pytest.approx(float(K_l[0]), abs=1e-12)
    assert out.replan_count == 1
    assert out.preview_x[-1] == pytest.approx(GOAL.x, abs=1e-9)
    assert out.preview_y[-1] == pytest.approx(GOAL.y, abs=1e-9)
    assert out.preview_theta[-1] == pytest.approx(GOAL.theta, abs=1e-9)


def test_latency_is_compensated_in_closed_loop():
    """With a 0.3 s compute latency (three periods) the goal is still reached."""
    res = run_closed_loop(PAPER_CASES[1], settings=ControllerSettings(goal=GOAL,
                                                                      compute_latency=0.3))
    dist, dtheta = res.final_error(GOAL)
    assert res.done and dist < 0.05 and dtheta < math.radians(2.0)
    # one solve at a time: about one re-plan per latency, not per period
    assert len(res.replan_times) < 0.5 * res.time[-1] / 0.1


def test_active_steering_reaches_a_hard_goal_heading():
    """Goal heading 126 deg with a weak user (2 N): passive on the way, active at the end."""
    goal = Goal(6.0, 6.0, 2.2, 1.0)
    res = run_closed_loop(PaperCase("turn-2", 2.0), settings=ControllerSettings(goal=goal))
    dist, dtheta = res.final_error(goal)
    print(f"turn-2: error {dist * 100:.2f} cm {math.degrees(dtheta):.2f} deg, "
          f"time in modes {res.mode_time}")
    assert res.done and dist < 0.05 and dtheta < math.radians(2.0)
    assert res.mode_time["passive"] > 5.0
    assert res.mode_time["active"] > 0.5
    assert res.mode[-2] == int(ControllerMode.ACTIVE)  # the approach is steered actively


def test_preview_unwrap_is_numpys():
    """The per-step unwrap of the preview headings equals np.unwrap plus the 2 pi shift."""
    rng = np.random.default_rng(3)
    for _ in range(500):
        c = np.cumsum(rng.normal(0.0, 1.5, N_PREVIEW))
        theta = np.arctan2(np.sin(c), np.cos(c))
        if rng.random() < 0.2:
            theta[3], theta[4] = math.pi, -math.pi
        near = rng.uniform(-10.0, 10.0)
        expected = np.unwrap(theta)
        expected += 2.0 * math.pi * round((near - expected[0]) / (2.0 * math.pi))
        assert_allclose(_unwrap(theta.tolist(), near), expected, rtol=0.0, atol=0.0)
