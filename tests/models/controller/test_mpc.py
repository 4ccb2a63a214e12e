"""Tests of models/controller/mpc.py: the paper's four closed loops and bad input."""

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from walkassist.errors import ParameterError
from walkassist.models.controller.closed_loop import (LIBRARY_CASES, PAPER_CASES, PaperCase,
                                                      run_closed_loop)
from walkassist.models.controller.mpc import (N_PREVIEW, ControllerMode, ControllerSettings,
                                              Goal, Measurement, MPCController, _unwrap)
from walkassist.models.controller.planner import BoundaryState, PlanMode
from walkassist.models.controller.safety import SafetySettings
from walkassist.models.slope import FlatSlope, LogisticSlope
from walkassist.models.walker.dynamics import WalkerModel, WalkerParameters, integrate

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
    # without a budget every mode is tried to its end (with one: see the budget tests)
    ctrl = MPCController(ControllerSettings(goal=goal, evaluation_budget=0))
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


def test_preview_is_the_whole_plan_and_changes_only_at_replans():
    """The preview: N_PREVIEW points equally spaced in plan time from the plan's start
    (the re-plan instant) to its end, the same at every step until the next re-plan."""
    ctrl = MPCController(ControllerSettings(goal=GOAL, period=0.2))
    first = ctrl.step(0.0, START, output_time=0.005)
    plan = ctrl.plan
    tr = plan.sample(np.linspace(0.0, plan.tf, N_PREVIEW))
    assert_allclose(first.preview_x, tr.x, rtol=0.0, atol=1e-12)
    assert_allclose(first.preview_y, tr.y, rtol=0.0, atol=1e-12)
    assert_allclose(first.preview_theta, tr.theta, rtol=0.0, atol=1e-12)
    assert first.preview_x[0] == pytest.approx(START.x, abs=1e-9)
    assert first.preview_y[0] == pytest.approx(START.y, abs=1e-9)
    later = ctrl.step(0.1, START, output_time=0.105)
    assert later.replan_count == first.replan_count == 1
    assert (later.preview_x, later.preview_y, later.preview_theta) == (
        first.preview_x, first.preview_y, first.preview_theta)
    moved = Measurement(0.0, 0.2, math.pi / 2, 1.0, 0.0, 0.0, 0.0, 10.0)
    replanned = ctrl.step(0.2, moved, output_time=0.205)
    assert replanned.replan_count == 2
    assert replanned.preview_y != first.preview_y
    assert replanned.preview_y[0] == pytest.approx(0.2, abs=1e-9)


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
    # unlimited, as before the budget: the case with its budget is in bench/planner.py
    res = run_closed_loop(PaperCase("turn-2", 2.0),
                          settings=ControllerSettings(goal=goal, evaluation_budget=0))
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


# -- safety: fallback, speed limit, time budget ---------------------------------------

SAFE = SafetySettings()


def test_every_mode_infeasible_brakes_to_the_safe_speed():
    """tau_max = 0.15 N m: no plan in any mode from t = 0 (issue 17: the walker used to
    roll free and reach 9 m/s). The fallback brakes at a comfortable deceleration to the
    safe speed and holds it against the 10 N push."""
    settings = ControllerSettings(goal=GOAL, params=WalkerParameters(tau_max=0.15))
    res = run_closed_loop(PAPER_CASES[1], settings=settings, t_max=20.0)
    v = res.state[:, 3]
    assert res.mode_time["fallback"] == pytest.approx(20.0, abs=1e-9)
    assert np.all(res.K_r >= SAFE.K_floor) and np.all(res.K_l >= SAFE.K_floor)
    assert np.all(res.state[:, 6] == 0.0)  # nothing injected
    assert np.max(v) <= 1.0 and np.all(np.diff(v) <= 1e-9)  # only ever slower
    assert np.max(-np.diff(v) / 0.01) <= SAFE.a_brake * 1.02
    assert v[-1] == pytest.approx(SAFE.v_safe, abs=0.01)
    # logged once, not at every failed re-plan
    assert 1 <= len(res.events) <= 3
    assert all(e.level == "warning" and e.message.startswith("fallback:") for e in res.events)


def _loop_with_measurement(F_measured, *, t_max=12.0, settings=None, slope=FlatSlope(),
                           f_m=10.0):
    """Closed loop in which the controller reads ``F_measured(t, F)`` as the force."""
    settings = settings or ControllerSettings(goal=GOAL)
    ctrl = MPCController(settings)
    params = WalkerParameters()
    state = (0.0, 0.0, math.pi / 2, 1.0, 0.0, 0.0, 0.0)
    rows = []
    for i in range(int(round(t_max / 0.01)) + 1):
        t = i * 0.01
        F = f_m * (1.0 + 0.2 * math.sin(math.pi * t / 2.0))
        z, dz, _, _ = slope.derivatives(state[1])
        out = ctrl.step(t, Measurement(*state[:5], math.atan(dz), z, F_measured(t, F)))
        rows.append((t, *state[:5], out.K_r, out.K_l, int(out.mode)))
        if out.done:
            break
        state = integrate(state, 0.01, F, out.K_r, out.K_l, params, slope)
    return np.array(rows), ctrl


def test_a_nan_force_measurement_brakes_safely_and_recovers():
    rows, ctrl = _loop_with_measurement(lambda t, F: math.nan if 2.0 <= t < 4.0 else F,
                                        t_max=16.0)
    t, v, K_r, K_l, mode = rows[:, 0], rows[:, 4], rows[:, 6], rows[:, 7], rows[:, 8]
    lost = (t >= 2.0) & (t < 4.0)
    assert np.all(mode[lost] == int(ControllerMode.FALLBACK))
    assert np.all(K_r[lost] >= SAFE.K_floor) and np.all(K_l[lost] >= SAFE.K_floor)
    # braking for the last force seen (the real one ripples by +-2 N, +-0.08 m/s^2):
    # slower at a comfortable rate, towards v_safe
    dv = np.diff(v[lost])
    assert np.all(dv <= 1e-3) and np.max(-dv / 0.01) <= SAFE.a_brake + 0.1
    assert v[lost][-1] == pytest.approx(SAFE.v_safe, abs=0.02)  # 0.7 m/s in 1.4 s
    texts = [e.message for e in ctrl.events]
    assert any("fallback: non-finite measurement F" in m for m in texts)
    assert any(m.startswith("recovered") for m in texts)
    # planning resumes from the slow walker (cold solves spread over a few re-plans by
    # the budget) within 1.5 s and still reaches the goal
    assert np.all(mode[t >= 5.5] != int(ControllerMode.FALLBACK))
    assert math.hypot(rows[-1, 1] - 6.0, rows[-1, 2] - 6.0) < 0.05


@pytest.mark.parametrize("v_max, f_m", [(1.5, 60.0), (1.05, 60.0), (1.05, 80.0)])
def test_downhill_with_a_strong_push_holds_the_speed_limit(v_max, f_m):
    """The paper's hill mirrored (0.5 m down, up to 14 deg) with a 60-80 N push. With
    converged plans the walker traverses the hill (less braking) and at 1.05 m/s, 80 N
    takes about 21 s instead of 10 (docs/controller.md), hence the 30 s."""
    slope = LogisticSlope(-0.5, 2.0, 3.0)
    z, dz, _, _ = slope.derivatives(6.0)
    goal = Goal(6.0, 6.0, math.pi / 2, 1.0, z, math.atan(dz))
    settings = ControllerSettings(goal=goal, safety=SafetySettings(v_max=v_max))
    rows, ctrl = _loop_with_measurement(lambda t, F: F, settings=settings, slope=slope,
                                        f_m=f_m, t_max=30.0)
    v, K_r, K_l, mode = rows[:, 4], rows[:, 6], rows[:, 7], rows[:, 8]
    assert np.max(v) <= v_max
    passive = mode <= int(ControllerMode.PASSIVE_FREE_HEADING)
    assert np.all(K_r[passive] >= 0.0) and np.all(K_l[passive] >= 0.0)
    assert math.hypot(rows[-1, 1] - 6.0, rows[-1, 2] - 6.0) < 0.05


def test_a_replan_out_of_time_keeps_the_plan():
    ctrl = MPCController(ControllerSettings(goal=GOAL))
    ctrl.step(0.0, START)
    plan = ctrl.plan
    ctrl.settings = replace(ctrl.settings, evaluation_budget=1)  # nothing fits any more
    moved = Measurement(0.0, 0.1, math.pi / 2, 1.0, 0.0, 0.0, 0.0, 10.0)
    out = ctrl.step(0.1, moved)
    assert ctrl.plan is plan and out.mode == ControllerMode.PASSIVE
    assert out.overrun_count == 1 and out.replan_count == 2
    (event,) = ctrl.pop_events()
    assert event.level == "warning" and "out of budget, kept the current plan" in event.message
    assert out.K_r == pytest.approx(float(plan.gains(0.1)[0][0]), abs=1e-12)


def test_a_first_plan_out_of_time_falls_back_and_resumes():
    """No plan to keep: fallback braking; the next re-plans continue the solve, at most
    max_resumes times, then the mode counts as failed."""
    ctrl = MPCController(ControllerSettings(goal=GOAL, evaluation_budget=1, max_resumes=2))
    out = ctrl.step(0.0, START)
    assert out.mode == ControllerMode.FALLBACK and out.overrun_count == 1
    assert out.K_r >= SAFE.K_floor and out.K_l >= SAFE.K_floor
    (event,) = ctrl.pop_events()
    assert "re-plan out of budget, no plan to keep" in event.message
    assert PlanMode.PASSIVE in ctrl._partial
    for k in (1, 2, 3):
        ctrl.step(0.1 * k, START)
    # passive resumed twice, then failed: the third cascade went on to the next mode
    assert PlanMode.PASSIVE in ctrl._failed_modes
    assert PlanMode.PASSIVE_FREE_HEADING in ctrl._partial
    ctrl.settings = replace(ctrl.settings, evaluation_budget=0)
    out = ctrl.step(0.4, START)
    assert out.mode != ControllerMode.FALLBACK  # planned again


def test_speed_limit_and_goal_speed_are_checked():
    with pytest.raises(ParameterError) as err:
        MPCController(ControllerSettings(goal=Goal(v=2.0), time_budget=-1.0,
                                         safety=SafetySettings(v_safe=3.0)))
    text = str(err.value)
    assert "goal_v = 2.0 must not exceed the speed limit" in text
    assert "time_budget" in text and "v_safe = 3.0 must not exceed v_max" in text


# -- receding horizon: distance-independent planning ----------------------------------

@pytest.mark.parametrize("goal_y, dt, period", [(300.0, 0.01, 0.1), (2000.0, 0.02, 0.2)])
def test_a_long_corridor_holds_the_walking_speed(goal_y, dt, period):
    """Issue 17: goal (6, 300) and (6, 2000) on flat ground with the 16 N user used to
    reach 2.4 and 16 m/s. With the receding horizon the speed stays within 0.1 m/s of
    the walking speed after the first metres, all the way, and the goal is reached.
    (2 km at a 0.02 s step, re-planning every 0.2 s: 100 000 steps, 10 000 re-plans;
    bench/planner.py runs it at the defaults.)"""
    goal = Goal(6.0, goal_y, math.pi / 2, 1.0)
    res = run_closed_loop(PAPER_CASES[2], settings=ControllerSettings(goal=goal, period=period),
                          dt=dt, t_max=1.1 * goal_y + 20.0)
    v, y = res.state[:, 3], res.state[:, 1]
    dist, dtheta = res.final_error(goal)
    print(f"corridor {goal_y:g} m: end {res.time[-1]:.1f} s, v after 5 m "
          f"{v[y > 5.0].min():.3f}..{v[y > 5.0].max():.3f} m/s, error {dist * 100:.2f} cm")
    assert res.done and dist < 0.05 and dtheta < math.radians(2.0)
    assert np.max(np.abs(v[y > 5.0] - goal.v)) < 0.1
    assert res.mode_time["fallback"] == 0.0
    assert res.time[-1] == pytest.approx(goal_y, rel=0.01)  # at 1 m/s, no detour


def test_the_receding_target_is_one_horizon_ahead_on_the_line_to_the_goal():
    ctrl = MPCController(ControllerSettings(goal=Goal(6.0, 300.0, math.pi / 2, 1.0),
                                            horizon=12.0))
    ctrl.step(0.0, START)
    plan = ctrl.plan
    d = math.hypot(6.0, 300.0)
    assert plan.goal.x == pytest.approx(12.0 * 6.0 / d, abs=1e-12)
    assert plan.goal.y == pytest.approx(12.0 * 300.0 / d, abs=1e-12)
    assert plan.goal.theta == pytest.approx(math.atan2(300.0, 6.0), abs=1e-12)
    assert plan.tf < 14.0  # about 12 m at 1 m/s, not 300
    # within 1.5 horizons: the goal itself
    near = MPCController(ControllerSettings(goal=Goal(6.0, 16.0, math.pi / 2, 1.0),
                                            horizon=12.0))
    near.step(0.0, START)
    assert (near.plan.goal.x, near.plan.goal.y) == (6.0, 16.0)


# -- the walker model: the paper's printed equations or the corrected ones --------------

def test_the_paper_model_reproduces_the_closed_loop_on_the_hill():
    """walker and controller with WalkerModel.PAPER: the hill-16 closed loop, to rounding
    (final state recorded with the converged planner of issue 25; before it, with plans
    stopped after one SLSQP iteration, the run ended at 9.46 s)."""
    paper = WalkerParameters(model=WalkerModel.PAPER)
    case = PAPER_CASES[3]
    res = run_closed_loop(case, plant=paper,
                          settings=ControllerSettings(goal=case.goal_state(), params=paper))
    assert res.time[-1] == pytest.approx(9.41, abs=1e-9)
    assert_allclose(res.state[-1], [5.999950300240325, 6.002336080557725, 1.5712297567115487,
                                    0.9996242960648768, 0.0006208684112547994,
                                    105.00461012575045, 0.0], rtol=1e-9, atol=1e-9)


def test_the_corrected_model_on_the_hill_reaches_the_goal_passively():
    res = run_closed_loop(PAPER_CASES[3])  # corrected walker and controller (defaults)
    dist, dtheta = res.final_error(PAPER_CASES[3].goal_state())
    print(f"hill-16, corrected model: {dist * 100:.2f} cm {math.degrees(dtheta):.2f} deg")
    assert res.done and dist < 0.01 and dtheta < math.radians(0.1)
    assert res.mode_time["passive"] == pytest.approx(res.time[-1], abs=1e-9)


def test_a_cpu_time_budget_runs_out_too():
    ctrl = MPCController(ControllerSettings(goal=GOAL, evaluation_budget=0, time_budget=1e-9))
    out = ctrl.step(0.0, START)
    assert out.mode == ControllerMode.FALLBACK and out.overrun_count == 1
    assert "out of budget" in ctrl.pop_events()[0].message


# -- bounded work per re-plan: budget, continuation, real-time iterations --------------

def test_a_solve_out_of_budget_is_continued_to_the_plan_it_would_have_given():
    """One evaluation per cascade: the first plan (6 evaluations) comes a few re-plans
    late, and it is the plan of the unbounded solve from the first measurement, to the
    bit."""
    whole = MPCController(ControllerSettings(goal=GOAL, evaluation_budget=0))
    whole.step(0.0, START)
    ctrl = MPCController(ControllerSettings(goal=GOAL, evaluation_budget=1, max_resumes=10))
    k = 0
    while ctrl.plan is None:
        out = ctrl.step(0.1 * k, START)
        assert out.mode == ControllerMode.FALLBACK or ctrl.plan is not None
        k += 1
    assert 3 <= k <= 10 and out.overrun_count == k - 1  # 7 measured
    assert max(ctrl.replan_evaluations) <= 1
    assert np.array_equal(ctrl.plan.decision, whole.plan.decision)
    assert ctrl.plan.start == BoundaryState(START.x, START.y, START.theta, START.v, START.omega)
    # it starts where its measurement was taken (t = 0), not at the re-plan that ended it
    assert out.K_r == pytest.approx(float(ctrl.plan.gains(0.1 * (k - 1))[0][0]), abs=1e-12)


@pytest.mark.parametrize("name", ["u-turn", "weak-user-hill", "sharp-heading",
                                  "start-at-rest"])
def test_the_work_of_every_replan_is_bounded_and_mostly_small(name):
    """The cases whose first plans need 100-1400 evaluations: no cascade does more than
    the budget, the typical one (a real-time iteration) a handful, and the goal is
    still reached."""
    case = next(c for c in LIBRARY_CASES if c.name == name)
    res = run_closed_loop(case)
    evals = np.array(res.replan_evaluations)
    dist, dtheta = res.final_error(case.goal_state())
    print(f"{name}: evaluations median {np.median(evals):.0f} max {evals.max():.0f}, "
          f"error {dist * 100:.2f} cm, modes {res.mode_time}")
    assert res.done and dist < 0.05 and dtheta < math.radians(2.0)
    assert evals.max() <= ControllerSettings().evaluation_budget
    # a handful: how many a real-time iteration takes is a count the last bits move
    # (sharp-heading: 7 under the portable profile, at most 6 natively on this machine)
    assert np.median(evals) <= 10


def test_a_goal_close_beside_and_behind_is_reached():
    """(0, 0, pi/2) to (1, -1, -pi/2), a tight turn: the cold solves are spread over
    re-plans while the walker brakes, then it plans and never falls back again. How many
    re-plans the cold solves take is a discrete outcome of the last bits: 7-15 under the
    OpenBLAS kernels Prescott, Nehalem, Sandybridge and Haswell (one thread, native
    numerics), 65 under the portable profile (measured): the physics bounds only that
    the gentle fallback braking keeps the walker rolling meanwhile."""
    case = PaperCase("beside-behind", 10.0, goal=(1.0, -1.0, -math.pi / 2))
    res = run_closed_loop(case)
    dist, dtheta = res.final_error(case.goal_state())
    print(f"beside-behind: {res.time[-1]:.2f} s, {dist * 100:.2f} cm, modes {res.mode_time}")
    assert res.done and dist < 0.05 and dtheta < math.radians(2.0)
    fallback = res.mode == int(ControllerMode.FALLBACK)
    first_plan = np.flatnonzero(~fallback)[0]
    assert first_plan > 1 and res.mode_time["fallback"] > 0.0  # the cold solves took re-plans
    assert not fallback[first_plan:].any()  # one spell, before the first plan
    assert res.state[:first_plan + 1, 3].min() > 0.1  # braked, never stopped [m/s]
    assert max(res.replan_evaluations) <= ControllerSettings().evaluation_budget


def test_a_start_at_rest_falls_back_only_before_its_first_plan():
    """When every mode waits for its retry the cascade tries them all again instead of
    falling back with a plan at hand (start-at-rest fell back again at 2.8-3.9 s)."""
    case = next(c for c in LIBRARY_CASES if c.name == "start-at-rest")
    res = run_closed_loop(case)
    planned = np.flatnonzero(res.mode != int(ControllerMode.FALLBACK))[0]
    # pushed from rest to 0.05 m/s, then planned: the re-plan at which the first plan
    # passes is a discrete choice that differs between BLAS kernels (with the planner of
    # issue 25: 0.6 s under Sandybridge, 0.7 s under Prescott, Nehalem and the portable
    # profile, 1.0 s under Haswell; one thread, measured); the physics bounds it below
    # by the plannable speed, above by the push's speed-up, well inside 1.5 s
    assert res.state[planned, 3] >= 0.05 and res.time[planned] < 1.5
    assert np.all(res.mode[planned:] != int(ControllerMode.FALLBACK))
    assert res.done


def test_a_mode_that_keeps_failing_is_retried_less_often():
    """Weak user on the steep hill: passive never works; its cheap retries back off
    from retry_period to 4 retry periods."""
    case = next(c for c in LIBRARY_CASES if c.name == "weak-user-hill")
    settings = ControllerSettings(goal=case.goal_state())
    res = run_closed_loop(case, settings=settings, t_max=6.0)
    ctrl = MPCController(settings)
    waits = []
    slope = case.slope()
    for t, row in zip(res.time, res.state):
        z, dz, _, _ = slope.derivatives(row[1])
        F = case.f_m * (1.0 + 0.2 * math.sin(math.pi * t / 2.0))
        ctrl.step(t, Measurement(*row[:5], float(math.atan(dz)), float(z), F))
        if PlanMode.PASSIVE in ctrl._failed_modes:
            waits.append(ctrl._failed_modes[PlanMode.PASSIVE][1])
    assert waits[0] == pytest.approx(settings.retry_period)
    assert max(waits) == pytest.approx(4.0 * settings.retry_period)
    assert np.all(np.diff(waits) >= 0.0)
