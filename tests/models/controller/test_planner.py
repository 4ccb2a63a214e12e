"""Tests of models/controller/planner.py: boundary conditions, open-loop replay, passivity."""

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from scipy.optimize import minimize

from walkassist.errors import ParameterError, PlanningError, PlanningTimeout
from walkassist.models.controller.closed_loop import PAPER_CASES, run_closed_loop
from walkassist.models.controller.flatness import FlatTrajectory
from walkassist.models.controller.planner import (BoundaryState, Budget, Objective, PlanMode,
                                                  PlannerSettings, Solve, _cold_start,
                                                  _Problem, _SlsqpRun, plan_trajectory)
from walkassist.models.slope import FlatSlope, LogisticSlope, PiecewiseCubicSlope, fit_cubic_slope
from walkassist.models.walker.dynamics import WalkerParameters, derivatives

PARAMS = WalkerParameters()
START = BoundaryState(0.0, 0.0, math.pi / 2, 1.0, 0.0)
GOAL = BoundaryState(6.0, 6.0, math.pi / 2, 1.0, 0.0)


def _state_at(plan, t):
    tr = plan.sample(t)
    return np.array([tr.x[0], tr.y[0], tr.theta_cos[0], tr.theta_sin[0], tr.v[0], tr.omega[0]])


def _expected(b):
    return np.array([b.x, b.y, math.cos(b.theta), math.sin(b.theta), b.v, b.omega])


def _assert_meets_constraints(plan, start, goal, settings=PlannerSettings()):
    """Every constraint of the planner's docstring, checked on the returned plan's own
    trajectory at the verification grid's times (a nonnegative ``plan.margin`` only
    says that the planner believed so)."""
    tr = plan.sample(np.linspace(0.0, plan.tf, settings.n_check))
    tau_max, K_max, tol = PARAMS.tau_max, settings.K_max, 1e-9
    w0 = min(start.v + PARAMS.b * start.omega, start.v - PARAMS.b * start.omega) / PARAMS.r
    for tau, w in ((tr.tau_r, tr.w_r), (tr.tau_l, tr.w_l)):
        assert np.max(np.abs(tau) - np.minimum(tau_max, K_max * np.abs(w))) <= tol
        assert np.min(w) >= min(tau_max / K_max, 0.5 * w0) - tol
        if plan.mode != PlanMode.ACTIVE:
            assert np.max(tau * w) <= tol  # passive: neither wheel drives
    assert np.min(tr.v) >= min(settings.v_min, 0.5 * start.v) - tol
    heading = tr.theta_cos * math.cos(goal.theta) + tr.theta_sin * math.sin(goal.theta)
    assert np.min(heading) >= min(math.cos(settings.max_heading_error),
                                  math.cos(start.theta - goal.theta) - 0.05) - tol
    chord = math.hypot(goal.x - start.x, goal.y - start.y)
    assert plan.tf <= settings.max_detour * chord / goal.v + 2.0 + tol


@pytest.mark.parametrize("mode", list(PlanMode))
def test_boundary_conditions_met(mode):
    slope = LogisticSlope(0.2, 2.0, 3.0)
    start = BoundaryState(0.3, -0.2, 1.4, 0.9, 0.1)
    plan = plan_trajectory(start, GOAL, F=12.0, slope=slope, params=PARAMS, mode=mode)
    assert_allclose(_state_at(plan, 0.0), _expected(start), atol=1e-9)
    end = _state_at(plan, plan.tf)
    goal = GOAL if mode != PlanMode.PASSIVE_FREE_HEADING else BoundaryState(
        GOAL.x, GOAL.y, plan.theta_final, GOAL.v, GOAL.omega)
    assert_allclose(end, _expected(goal), atol=1e-9)
    _assert_meets_constraints(plan, start, GOAL)


def _replay(plan, F, slope, h=2e-3):
    """RK4 of the plant with the plan's time-varying gains (evaluated at stage times)."""
    n = int(math.ceil(plan.tf / h))
    h = plan.tf / n
    K_r, K_l = plan.gains(np.arange(2 * n + 1) * (h / 2))
    tr0 = plan.sample(0.0)
    s = np.array([tr0.x[0], tr0.y[0], tr0.theta[0], tr0.v[0], tr0.omega[0], 0.0, 0.0])
    f = lambda st, j: np.array(derivatives(tuple(st), F, K_r[j], K_l[j], PARAMS, slope))
    for i in range(n):
        k1 = f(s, 2 * i)
        k2 = f(s + 0.5 * h * k1, 2 * i + 1)
        k3 = f(s + 0.5 * h * k2, 2 * i + 1)
        k4 = f(s + h * k3, 2 * i + 2)
        s = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def _random_plan(seed, mode):
    """A plan for the first random boundary conditions of ``seed`` that are feasible."""
    rng = np.random.default_rng(seed)
    for _ in range(20):
        start = BoundaryState(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5),
                              math.pi / 2 + rng.uniform(-0.4, 0.4), rng.uniform(0.8, 1.2),
                              rng.uniform(-0.1, 0.1))
        goal = BoundaryState(rng.uniform(2.0, 4.0), rng.uniform(3.0, 5.0),
                             math.pi / 2 + rng.uniform(-0.3, 0.3), rng.uniform(0.8, 1.2), 0.0)
        F = rng.uniform(8.0, 16.0)
        slope = FlatSlope() if seed % 2 else LogisticSlope(0.2, 2.0, rng.uniform(1.0, 3.0))
        try:
            return plan_trajectory(start, goal, F=F, slope=slope, params=PARAMS, mode=mode), F, slope
        except PlanningError:
            continue
    raise AssertionError("no feasible random boundary conditions")


@pytest.mark.parametrize("seed, mode", [(1, PlanMode.PASSIVE), (2, PlanMode.PASSIVE),
                                        (3, PlanMode.ACTIVE), (4, PlanMode.ACTIVE)])
def test_open_loop_replay_reproduces_plan(seed, mode):
    """Random feasible boundary conditions: planned gains fed open-loop to the walker model."""
    plan, F, slope = _random_plan(seed, mode)
    end = _replay(plan, F, slope)
    tr = plan.sample(plan.tf)
    assert math.hypot(end[0] - tr.x[0], end[1] - tr.y[0]) < 1e-6
    assert abs(np.angle(np.exp(1j * (end[2] - tr.theta[0])))) < 1e-6


@pytest.mark.parametrize("seed, mode", [(1, PlanMode.PASSIVE), (2, PlanMode.ACTIVE),
                                        (3, PlanMode.PASSIVE_FREE_HEADING),
                                        (4, PlanMode.PASSIVE)])
def test_gains_at_one_time_are_the_plans_gains(seed, mode):
    """The controller's per-step path (Horner, floats) gives gains() to 1e-12 N m s/rad."""
    plan, _, _ = _random_plan(seed, mode)
    ts = np.linspace(-0.2, plan.tf + 0.2, 1001)
    K_r, K_l = plan.gains(ts)
    fast = np.array([plan.gains_at(float(t)) for t in ts])
    assert all(type(k) is float for k in plan.gains_at(0.5 * plan.tf))
    assert np.max(np.abs(K_r)) > 0.01  # the comparison is not of zeros
    assert_allclose(fast[:, 0], K_r, rtol=0.0, atol=1e-12)
    assert_allclose(fast[:, 1], K_l, rtol=0.0, atol=1e-12)


def test_gains_at_and_preview_on_the_controllers_cubic_slope():
    slope = fit_cubic_slope(0.0, 0.0, 0.0, 6.0, 0.2, 0.08)
    plan = plan_trajectory(START, GOAL, F=16.0, slope=slope, params=PARAMS,
                           mode=PlanMode.ACTIVE)
    ts = np.linspace(0.0, plan.tf, 301)
    K_r, K_l = plan.gains(ts)
    fast = np.array([plan.gains_at(float(t)) for t in ts])
    assert_allclose(fast, np.stack([K_r, K_l], axis=1), rtol=0.0, atol=1e-12)
    for t in (0.0, 0.37 * plan.tf, plan.tf, plan.tf + 1.0):
        tr = plan.sample(np.linspace(min(t, plan.tf), plan.tf, 10))
        x, y, theta = plan.preview(t, 10)
        assert_allclose(x, tr.x, rtol=0.0, atol=1e-12)
        assert_allclose(y, tr.y, rtol=0.0, atol=1e-12)
        assert_allclose(theta, tr.theta, rtol=0.0, atol=1e-12)
    assert_allclose(plan.preview(plan.tf, 10)[1], GOAL.y, atol=1e-9)


def test_gains_at_with_numpy_scalars_in_the_slope():
    """The straight-line fit (goal within 1 mm in y) keeps np.tan's numpy scalar."""
    slope = fit_cubic_slope(0.0, 0.0, 0.05, 0.0005, 0.0, 0.05)
    assert type(slope.d1) is not float
    plan = plan_trajectory(START, GOAL, F=16.0, slope=slope, params=PARAMS,
                           mode=PlanMode.ACTIVE)
    ts = np.linspace(0.0, plan.tf, 101)
    K_r, K_l = plan.gains(ts)
    fast = [plan.gains_at(float(t)) for t in ts]
    assert all(type(k) is float for pair in fast for k in pair)
    assert_allclose(np.array(fast), np.stack([K_r, K_l], axis=1), rtol=0.0, atol=1e-12)


def test_passive_plan_has_nonnegative_gains():
    plan = plan_trajectory(START, GOAL, F=6.0, slope=FlatSlope(), params=PARAMS,
                           mode=PlanMode.PASSIVE)
    tr = plan.sample(np.linspace(0.0, plan.tf, 2001))
    # raw torque times wheel speed (no clipping involved): never drives
    assert np.max(tr.tau_r * tr.w_r) <= 0.0
    assert np.max(tr.tau_l * tr.w_l) <= 0.0
    K_r, K_l = -tr.tau_r / tr.w_r, -tr.tau_l / tr.w_l
    assert K_r.min() >= 0.0 and K_l.min() >= 0.0
    assert np.max(np.abs(np.concatenate([tr.tau_r, tr.tau_l]))) <= PARAMS.tau_max


def test_active_plan_respects_torque_limit_on_fine_grid():
    plan = plan_trajectory(START, BoundaryState(2.0, 3.0, 0.0, 1.0), F=6.0, slope=FlatSlope(),
                           params=PARAMS, mode=PlanMode.ACTIVE)
    tr = plan.sample(np.linspace(0.0, plan.tf, 2001))
    assert np.max(np.abs(np.concatenate([tr.tau_r, tr.tau_l]))) <= PARAMS.tau_max
    _assert_meets_constraints(plan, START, BoundaryState(2.0, 3.0, 0.0, 1.0))


@pytest.mark.parametrize("objective", list(Objective))
def test_objectives_give_feasible_plans(objective):
    plan = plan_trajectory(START, GOAL, F=10.0, slope=FlatSlope(), params=PARAMS,
                           mode=PlanMode.ACTIVE, settings=PlannerSettings(objective=objective))
    assert math.isfinite(plan.cost)
    _assert_meets_constraints(plan, START, GOAL)


def test_minimum_time_is_faster_than_walking_speed():
    kw = dict(F=10.0, slope=FlatSlope(), params=PARAMS, mode=PlanMode.ACTIVE)
    slow = plan_trajectory(START, GOAL, **kw)
    fast = plan_trajectory(START, GOAL, settings=PlannerSettings(objective=Objective.MINIMUM_TIME), **kw)
    assert fast.tf < slow.tf - 0.5


def test_warm_start_needs_fewer_iterations():
    kw = dict(F=10.0, slope=FlatSlope(), params=PARAMS, mode=PlanMode.PASSIVE)
    first = plan_trajectory(START, GOAL, **kw)
    tr = first.sample(0.1)
    moved = BoundaryState(float(tr.x[0]), float(tr.y[0]), float(tr.theta[0]),
                          float(tr.v[0]), float(tr.omega[0]))
    # the same tolerance (a cold solve stops at ftol_cold by default)
    cold = plan_trajectory(moved, GOAL, settings=PlannerSettings(ftol_cold=1e-6), **kw)
    warm = plan_trajectory(moved, GOAL, warm_start=(first, 0.1), **kw)
    assert warm.iterations < cold.iterations
    assert_allclose(warm.tf, first.tf - 0.1, atol=0.05)


@pytest.mark.parametrize("goal", [
    BoundaryState(0.0, -3.0, math.pi / 2, 1.0),    # behind, at the walker's own heading
    BoundaryState(0.2, 0.3, 0.0, 1.0),             # too close to turn there
])
def test_unreachable_goal_raises(goal):
    with pytest.raises(PlanningError, match="no feasible plan"):
        plan_trajectory(START, goal, F=10.0, slope=FlatSlope(), params=PARAMS,
                        mode=PlanMode.ACTIVE)


def test_bad_measurement_raises():
    with pytest.raises(PlanningError, match="non-finite"):
        plan_trajectory(BoundaryState(math.nan, 0.0, 0.0, 1.0), GOAL, F=10.0,
                        slope=FlatSlope(), params=PARAMS)
    with pytest.raises(PlanningError, match="too low"):
        plan_trajectory(BoundaryState(0.0, 0.0, 0.0, 0.0), GOAL, F=10.0,
                        slope=FlatSlope(), params=PARAMS)


def test_settings_validation_gathers_problems():
    with pytest.raises(ParameterError) as err:
        PlannerSettings(n_modes=-1, n_grid=3, K_max=0.0).validate()
    assert len(err.value.problems) >= 3
    assert isinstance(err.value, ValueError)


def _injected_energy(plan):
    t = np.linspace(0.0, plan.tf, 4001)
    tr = plan.sample(t)
    power = np.maximum(tr.tau_r * tr.w_r, 0.0) + np.maximum(tr.tau_l * tr.w_l, 0.0)
    return float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t)))


def test_objectives_trade_as_named_on_a_steep_hill():
    """Uphill with a weak user: each objective wins on its own measure."""
    kw = dict(F=4.0, slope=LogisticSlope(0.5, 2.0, 3.0), params=PARAMS, mode=PlanMode.ACTIVE)
    plans = {o: plan_trajectory(START, GOAL, settings=PlannerSettings(objective=o), **kw)
             for o in Objective}
    speed_err = {o: float(np.sqrt(np.mean((p.sample(np.linspace(0, p.tf, 500)).v - 1.0) ** 2)))
                 for o, p in plans.items()}
    energy = {o: _injected_energy(p) for o, p in plans.items()}
    assert min(plans.values(), key=lambda p: p.tf) is plans[Objective.MINIMUM_TIME]
    assert min(speed_err, key=speed_err.get) == Objective.WALKING_SPEED
    assert min(energy, key=energy.get) == Objective.MINIMUM_ACTIVE_ENERGY


@pytest.mark.parametrize("start, goal, mode, F", [
    # slow start: the wheels turn below tau_max / K_max, the gain limit binds
    (BoundaryState(0.0, 0.0, math.pi / 2, 0.15), BoundaryState(0.5, 3.0, math.pi / 2, 1.0),
     PlanMode.ACTIVE, 10.0),
    # hard braking to a slow goal: the speed floor binds
    (BoundaryState(0.0, 0.0, math.pi / 2, 1.2), BoundaryState(0.0, 1.5, math.pi / 2, 0.31),
     PlanMode.PASSIVE, 1.0),
    # a goal beside the walker at its heading: the heading bound binds
    (START, BoundaryState(3.0, 0.5, math.pi / 2, 1.0), PlanMode.ACTIVE, 10.0),
], ids=["gain-limit", "speed-floor", "heading-bound"])
def test_plans_where_a_constraint_binds_meet_it(start, goal, mode, F):
    plan = plan_trajectory(start, goal, F=F, slope=FlatSlope(), params=PARAMS, mode=mode)
    _assert_meets_constraints(plan, start, goal)


def test_a_plan_that_fails_verification_is_refused():
    # a 6-point optimiser grid without margin: the passive optimum drives a little
    # between the grid points; without refinement it is refused, with it repaired
    settings = PlannerSettings(n_grid=6, margin=0.0)
    kw = dict(F=6.0, slope=FlatSlope(), params=PARAMS, mode=PlanMode.PASSIVE, settings=settings)
    with pytest.raises(PlanningError, match="no feasible plan .* on the verification grid"):
        plan_trajectory(START, GOAL, refine=False, **kw)
    _assert_meets_constraints(plan_trajectory(START, GOAL, **kw), START, GOAL, settings)


# -- the SLSQP driver: minimize's iterates, resumable ---------------------------------

@pytest.mark.parametrize("mode", list(PlanMode))
def test_the_slsqp_driver_takes_the_iterates_of_minimize(mode):
    """_SlsqpRun drives SciPy's reverse-communication SLSQP step itself; run to the end
    it must give what scipy.optimize.minimize gives with the same functions, to the
    bit (guards the private step's interface across SciPy versions)."""
    problem = _Problem(START, GOAL, 10.0, LogisticSlope(0.2, 2.0, 3.0), PARAMS, mode,
                       PlannerSettings())
    x0 = _cold_start(problem)
    ours = _SlsqpRun(problem, x0, 20, 1e-3, 100)
    ours.advance(None, None)
    ref = _SlsqpRun(problem, x0, 20, 1e-3, 100)  # its cached functions, minimize's loop
    ref._jac(ref.x, None)  # the first Jacobian fixes the scaling, as advance does
    bounds = [(None if np.isnan(lo) else lo, None if np.isnan(hi) else hi)
              for lo, hi in zip(ref._xl, ref._xu)]
    res = minimize(lambda z: ref._value(z, None)["J"], ref.x.copy(),
                   jac=lambda z: ref._jac(z, None)["gJ"], method="SLSQP", bounds=bounds,
                   constraints=[{"type": "ineq", "fun": lambda z: ref._value(z, None)["c"],
                                 "jac": lambda z: ref._jac(z, None)["gC"]}],
                   options={"maxiter": 100, "ftol": PlannerSettings().ftol})
    assert np.all(np.isnan(ref._xl)) and bounds == [(None, None)] * problem.n_var
    assert ours.nit == res.nit and ours.nit > 3
    assert np.array_equal(ours.x, res.x)
    assert ours._fun == res.fun  # the scaled objective (ours.fun: the objective itself)


def test_a_solve_stopped_by_its_budget_continues_exactly():
    """Two evaluations at a time: the same plan, to the bit, as one unbounded solve."""
    kw = dict(F=10.0, slope=LogisticSlope(0.2, 2.0, 3.0), params=PARAMS,
              settings=PlannerSettings(ftol_cold=1e-6))
    whole = plan_trajectory(START, GOAL, **kw)
    solve = Solve(START, GOAL, **kw)
    stops = 0
    while True:
        try:
            plan = solve.advance(budget=Budget(evaluations=2))
            break
        except PlanningTimeout as err:
            assert err.solve is solve
            stops += 1
    assert stops >= 4  # about 12 evaluations
    assert np.array_equal(plan.decision, whole.decision)
    assert plan.iterations == whole.iterations
    assert round(solve.evaluations) == round(whole_evaluations(kw))


def whole_evaluations(kw):
    solve = Solve(START, GOAL, **kw)
    solve.advance()
    return solve.evaluations


def test_a_real_time_iteration_takes_a_feasible_iterate_of_a_warm_solve():
    """Goal heading 2.2 rad, free final heading: warm from a settled plan, one SLSQP
    iteration gives a verified plan where a full solve takes several; the plan is
    settled too, a cold one is not."""
    goal = BoundaryState(6.0, 6.0, 2.2, 1.0, 0.0)
    kw = dict(F=10.0, slope=FlatSlope(), params=PARAMS, mode=PlanMode.PASSIVE_FREE_HEADING)

    def moved(plan):
        tr = plan.sample(0.1)
        return BoundaryState(float(tr.x[0]), float(tr.y[0]) + 0.01, float(tr.theta[0]),
                             float(tr.v[0]), float(tr.omega[0]))

    cold = plan_trajectory(START, goal, **kw)
    warm = plan_trajectory(moved(cold), goal, warm_start=(cold, 0.1), **kw)
    assert not cold.settled and warm.settled  # converged from a warm start
    start = moved(warm)
    full = plan_trajectory(start, goal, warm_start=(warm, 0.1), **kw)
    rti = plan_trajectory(start, goal, warm_start=(warm, 0.1), iterations=1, **kw)
    assert full.iterations >= 4
    assert rti.iterations == 1 and rti.settled
    assert rti.margin >= 0.0
    _assert_meets_constraints(rti, start, goal)
    assert rti.cost < 1.05 * full.cost  # near the optimum already


# -- exact derivatives and converged plans (issue 25) ----------------------------------

def _complex_step(problem, x, grid, residuals=False):
    """(J, c, dJ/dx, dc/dx[, dr/dx]) on ``grid`` from one complex batch (as the driver
    does; r: the objective's residuals)."""
    h = 1e-20
    P = x[None, :] + 1j * h * np.eye(problem.n_var)
    tr = problem.trajectory(P, grid)
    J, C = problem.objective(tr, P), problem.constraints(tr, 0.0)
    out = (J[0].real, C[0].real, J.imag / h, C.imag.T / h)
    return out + (problem.residuals(tr, P).imag.T / h,) if residuals else out


@pytest.mark.parametrize("objective", list(Objective))
@pytest.mark.parametrize("mode", list(PlanMode))
@pytest.mark.parametrize("slope", [LogisticSlope(0.2, 2.0, 3.0),
                                   fit_cubic_slope(0.0, 0.0, 0.1, 6.0, 0.2, 0.0)],
                         ids=["logistic", "cubic"])
def test_the_complex_step_derivatives_match_finite_differences(objective, mode, slope):
    """The exact first derivatives of objective and constraints with respect to the
    decision vector (mode coefficients, accelerations, duration, heading) against
    central differences, at a point away from the start's straight line."""
    problem = _Problem(START, GOAL, 10.0, slope, PARAMS, mode,
                       PlannerSettings(objective=objective, v_max=1.5, speed_band=0.3))
    x = _cold_start(problem)
    x[:2 * problem.k] = np.linspace(-0.3, 0.4, 2 * problem.k)
    x[2 * problem.k:2 * problem.k + 2] = (0.05, -0.04)
    J, c, gJ, gC = _complex_step(problem, x, 20)
    d = 1e-6
    fd_J, fd_C = np.empty_like(gJ), np.empty_like(gC)
    for j in range(problem.n_var):
        e = np.zeros_like(x)
        e[j] = d
        tp, tm = problem.trajectory((x + e)[None, :], 20), problem.trajectory((x - e)[None, :], 20)
        fd_J[j] = (problem.objective(tp, (x + e)[None, :])[0]
                   - problem.objective(tm, (x - e)[None, :])[0]) / (2 * d)
        fd_C[:, j] = (problem.constraints(tp, 0.0)[0] - problem.constraints(tm, 0.0)[0]) / (2 * d)
    assert np.all(np.isfinite(gJ)) and np.abs(gC).max() > 0.1
    assert_allclose(gJ, fd_J, rtol=1e-5, atol=1e-8 * max(1.0, np.abs(fd_J).max()))
    assert_allclose(gC, fd_C, rtol=1e-5, atol=1e-6)


def _kkt_residual(plan) -> tuple:
    """(stationarity residual, smallest constraint) of a plan on its grid. The residual
    is what is left of the gradient of J after the best non-negative combination of the
    gradients of the (nearly) active constraints and bounds, measured as the relative
    decrease of J a Gauss-Newton step along it would give: r^T H^-1 r / (2 J), H =
    2 J_r^T J_r (an estimate of the relative optimality gap)."""
    from scipy.optimize import nnls

    pr = plan._problem
    J, c, gJ, gC, gR = _complex_step(pr, plan.decision, plan.grid, residuals=True)
    c = c - plan.grid_margin
    active = c < 1e-5
    A = gC[active]
    i_tf = 2 * pr.k + 2
    tf = plan.decision[i_tf]
    for bound, sign in ((tf - pr.settings.tf_min, 1.0), (pr.tf_hi - tf, -1.0)):
        if bound < 1e-6:
            row = np.zeros(pr.n_var)
            row[i_tf] = sign
            A = np.vstack([A, row])
    r = gJ - A.T @ nnls(A.T, gJ)[0] if A.size else gJ
    H = 2.0 * gR.T @ gR
    H += 1e-6 * np.trace(H) / H.shape[0] * np.eye(H.shape[0])
    return float(r @ np.linalg.solve(H, r)) / (2.0 * J), float(c.min())


def test_a_used_plan_of_the_closed_loop_meets_the_kkt_conditions():
    """A plan the controller used mid-run (flat, 10 N, a real-time iteration from the
    previous plan): feasible on its grid and stationary, the objective's gradient a
    non-negative combination of the active constraints' gradients up to what would gain
    0.1 % of J (measured: 2e-8); the same plan with its mode coefficients 10 %
    larger is not (the measure can fail)."""
    res = run_closed_loop(PAPER_CASES[1], record_plans=True)
    assert len(res.plans) == len(res.replan_times)
    plan = res.plans[40]
    assert plan.grid == 20 and plan.settled
    residual, c_min = _kkt_residual(plan)
    print(f"KKT residual {residual:.2e}, smallest constraint {c_min:.2e}")
    assert residual < 1e-3 and c_min > -1e-6
    moved = replace(plan, decision=plan.decision * np.r_[np.full(2 * plan._problem.k, 1.1),
                                                         np.ones(3)])
    print(f"moved: {_kkt_residual(moved)[0]:.2e}")
    assert _kkt_residual(moved)[0] > 1e-2


@pytest.mark.parametrize("slope", [FlatSlope(), LogisticSlope(0.5, 2.0, 3.0),
                                   fit_cubic_slope(0.0, 0.0, 0.1, 6.0, 0.2, 0.0),
                                   PiecewiseCubicSlope.from_text("0 0; 2 0.3; 4 0.1")],
                         ids=["flat", "logistic", "cubic", "table"])
def test_the_slopes_fourth_derivative_is_that_of_the_third(slope):
    """The complex-step derivatives of the flat map need z''''(y) (for the change of
    z''' along a perturbed path): against central differences of z''', away from the
    table's knots (where z''' jumps)."""
    y = np.array([-1.0, 0.7, 1.3, 2.9, 3.3, 5.5])
    d = 1e-4
    fd = (slope.derivatives(y + d)[3] - slope.derivatives(y - d)[3]) / (2 * d)
    assert_allclose(slope.fourth_derivative(y), fd, rtol=1e-6, atol=1e-8)
    assert slope.fourth_derivative(y).shape == y.shape


def test_the_programme_holds_the_gain_limit_and_the_wheel_speed_floor():
    """The plans above keep clear of the gain limit and of the wheel speed floor (the
    converged plans of issue 25 came no closer than 4.9e-3 N m resp. 0.058 rad/s to them
    in 161 straight walks: start 0.05-0.3 m/s, goal 1-3 m ahead at 0.5-1.2 m/s, F 5-20 N,
    active and passive), so the programme's constraints themselves: a state that breaks only
    the gain limit (slow wheels, a torque below tau_max but above K_max w), or only the
    wheel speed floor (a turn that slows one wheel below w_lo while the walker's speed
    stays above its floor), is infeasible; the same state within the limit is not."""
    settings = PlannerSettings()
    start = BoundaryState(0.0, 0.0, math.pi / 2, 0.05)
    goal = BoundaryState(0.0, 3.0, math.pi / 2, 1.0)
    problem = _Problem(start, goal, 10.0, FlatSlope(), PARAMS, PlanMode.ACTIVE, settings)
    r, b, K = PARAMS.r, PARAMS.b, settings.K_max
    w_gain = PARAMS.tau_max / K  # below this wheel speed the gain law limits the torque
    assert problem.w_lo < w_gain

    def worst(v, omega, tau):
        """The smallest constraint of walking straight up at v [m/s] turning at omega
        [rad/s] with torque tau [N m] on both wheels (< 0: infeasible)."""
        one = np.ones((1, 1))
        tr = FlatTrajectory(
            x=0 * one, y=one, theta_cos=0 * one, theta_sin=one, v=v * one, v_dot=0 * one,
            omega=omega * one, omega_dot=0 * one, alpha_sin=0 * one, alpha_dot=0 * one,
            tau_r=tau * one, tau_l=tau * one, w_r=(v + b * omega) / r * one,
            w_l=(v - b * omega) / r * one)
        return float(np.min(problem.constraints(tr, 0.0)))

    w = 0.5 * (problem.w_lo + w_gain)  # above the floor, below the gain law's torque
    assert worst(w * r, 0.0, 0.9 * K * w) > 0.0
    assert worst(w * r, 0.0, 1.1 * K * w) < 0.0 and 1.1 * K * w < PARAMS.tau_max
    v = 4.0 * problem.v_lo  # the walker fast enough, its left wheel too slow ...
    omega_slow = (v - 0.5 * problem.w_lo * r) / b
    omega_fine = (v - 2.0 * problem.w_lo * r) / b  # ... or not
    assert worst(v, omega_fine, 0.0) > 0.0
    assert worst(v, omega_slow, 0.0) < 0.0
