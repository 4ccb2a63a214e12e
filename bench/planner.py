"""Re-planning latency and optimality of the controller's plans, over the paper's cases
and the scenario library.

Runs the in-process closed loop (controller model and walker model, no FMI) of each
case of paper section VI and of the scenario library (corridors of 100 m, 300 m and
2 km, a U-turn, a weak user on a steep hill, a downhill walk, a sharp final heading, a
start at rest: ``LIBRARY_CASES``) at the controller's defaults, and prints per case:

- the outcome (goal error, largest speed, time in each mode);
- the wall time and the CPU time of every re-planning cascade (passive -> passive with
  free heading -> active, verification included): median, 95th percentile and maximum,
  and the evaluations it did (as the controller's ``evaluation_budget`` counts them: the
  deterministic measure of its work);
- the optimality gap (J_used - J_ref) / J_ref of every plan the controller used, where
  J_ref is a tightly converged reference solve of the same recorded programme (the
  plan's start, goal, force, slope, mode, grid and margin): the planner's SLSQP at a
  relative tolerance of 1e-10 from several starts (the used plan, the cold start, the
  optimum of the programme without its margin),
  each run again from its result until it stops improving, the best feasible
  (constraints met on the grid to 1e-6, SLSQP's own tolerance); with ``--independent`` also SciPy's
  ``minimize(method="SLSQP")`` on the unscaled programme with its own finite
  differences (ftol 1e-15) from the used plan.

Goals: per case, gap median <= 0.1 %, p95 <= 1 %, max <= 5 %; latency median <= 1.5 ms
and max <= 10 ms (wall, on a quiet machine: the load average is printed; the CPU time
is beside it because wall time on a shared machine includes waiting for a core).

Small-matrix numerics run with one BLAS thread (set here before numpy loads). Both
numerics profiles (walkassist/blas.py) are measured in one run, one after the other, each
in a process of its own, and compared at the end (``--numerics portable|native``: one).

Usage: ``python bench/planner.py [--paper] [--case NAME ...] [--repeat N]
[--independent] [--figure PATH] [--numerics P]`` (``--paper``: the paper's four cases only; the
library's 2 km corridor alone is 20 000 re-plans and takes minutes with the gaps).
"""

from __future__ import annotations

import os

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402

from walkassist.blas import native_env, numerics_record, numerics_summary  # noqa: E402
from walkassist.models.controller.closed_loop import (LIBRARY_CASES, PAPER_CASES,  # noqa: E402
                                                      run_closed_loop)
from walkassist.models.controller import planner as _planner  # noqa: E402

MEDIAN_GOAL, MAX_GOAL = 1.5e-3, 10e-3  # [s], wall, per case
GAP_GOALS = (0.1, 1.0, 5.0)  # [%] median, p95, max, per case
FEASIBLE = -1e-6  # smallest grid constraint (margin included) of a feasible reference
REFERENCE_FTOL = 1e-10  # the reference solves' relative tolerance


def _stats(values_s) -> str:
    ms = np.asarray(values_s) * 1e3
    return (f"median {np.median(ms):6.2f}  p95 {np.percentile(ms, 95):6.2f}  "
            f"max {ms.max():6.2f} ms")


def _grid_value(problem, x, grid: int, margin: float) -> tuple:
    """(objective, smallest constraint incl. the bounds) of ``x`` on the plan's grid."""
    with np.errstate(all="ignore"):
        tr = problem.trajectory(x[None, :], grid)
        J = float(problem.objective(tr, x[None, :])[0])
        c = float(np.min(problem.constraints(tr, margin)))
    s = problem.settings
    tf = x[2 * problem.k + 2]
    c = min(c, tf - s.tf_min, problem.tf_hi - tf)
    return (J, c) if math.isfinite(J) and math.isfinite(c) else (math.inf, -math.inf)


def _tight_runs(problem, x0, grid, margin) -> np.ndarray | None:
    """The planner's SLSQP at REFERENCE_FTOL from x0, again from its result while that
    improves the objective (each run scaled where it starts)."""
    best, best_J = None, math.inf
    x = x0
    for _ in range(4):
        run = _planner._SlsqpRun(problem, x, grid, margin, 400)
        try:
            run.advance(None, None)
        except (ValueError, np.linalg.LinAlgError):
            break
        x = run.decision
        J, c = _grid_value(problem, x, grid, margin)
        if not (c >= FEASIBLE and J < best_J * (1.0 - 1e-13)):
            break
        best, best_J = x.copy(), J
    return best


def _independent(problem, x0, grid, margin) -> np.ndarray | None:
    """SciPy's own SLSQP driver on the unscaled programme (its finite differences)."""
    from scipy.optimize import minimize

    i_tf = 2 * problem.k + 2
    bounds = [(None, None)] * problem.n_var
    bounds[i_tf] = (problem.settings.tf_min, problem.tf_hi)
    if problem.mode == _planner.PlanMode.PASSIVE_FREE_HEADING:
        bounds[-1] = (problem.goal.theta - math.pi / 2, problem.goal.theta + math.pi / 2)

    def value(x):
        with np.errstate(all="ignore"):
            tr = problem.trajectory(x[None, :], grid)
            return float(problem.objective(tr, x[None, :])[0])

    def cons(x):
        with np.errstate(all="ignore"):
            return problem.constraints(problem.trajectory(x[None, :], grid), margin)[0]

    res = minimize(value, x0, method="SLSQP", bounds=bounds,
                   constraints=[{"type": "ineq", "fun": cons}],
                   options={"maxiter": 500, "ftol": 1e-15})
    return res.x if np.all(np.isfinite(res.x)) else None


def reference_gap(plan, *, independent: bool = False) -> tuple:
    """Relative gap (J_used - J_ref) / J_ref of a used plan against the best feasible of
    the reference solves of its programme, and whether that programme is the plan's own
    (True) or, where the reference solves find none feasible with the margin, the one
    without the margin (False: the verification's constraints on the optimiser's grid;
    its optimum is lower, so the gap is an upper bound). NaN when neither is feasible."""
    pr = plan._problem
    problem = _planner._Problem(pr.start, pr.goal, pr.F, pr.slope, pr.params, pr.mode,
                                replace(pr.settings, ftol=REFERENCE_FTOL, max_evaluations=0))
    grid, margin = plan.grid, plan.grid_margin
    J_used, _ = _grid_value(problem, plan.decision, grid, margin)
    cold = _planner._cold_start(problem)
    # the optimum without the margin is a start too: near the programme's feasibility
    # limit SLSQP can stall at an infeasible point of the tightened programme
    loose = [_tight_runs(problem, x0, grid, 0.0) for x0 in (plan.decision, cold)]
    starts = [plan.decision, cold] + [x for x in loose if x is not None]
    candidates = [_tight_runs(problem, x0, grid, margin) for x0 in starts]
    if independent:
        candidates.append(_independent(problem, plan.decision, grid, margin))
    for m, xs in ((margin, candidates), (0.0, loose)):
        values = [_grid_value(problem, x, grid, m) for x in xs if x is not None]
        feasible = [J for J, c in values if c >= FEASIBLE]
        if feasible:
            best = min(feasible)
            return (J_used - best) / best, m == margin
    return math.nan, False


def _figure(path: str, rows: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    floor = 1e-7  # [%] gaps below are drawn here
    for name, gaps, wall in rows:
        g = np.sort(np.maximum(np.asarray(gaps) * 100.0, floor))
        ax1.plot(g, np.arange(1, g.size + 1) / g.size, label=name)
        w = np.sort(np.asarray(wall) * 1e3)
        ax2.plot(w, np.arange(1, w.size + 1) / w.size, label=name)
    for ax, goals in ((ax1, GAP_GOALS), (ax2, (MEDIAN_GOAL * 1e3, MAX_GOAL * 1e3))):
        for gx in goals:
            ax.axvline(gx, color="0.6", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_ylabel("fraction of used plans" if ax is ax1 else "fraction of re-plans")
        ax.grid(True, which="both", lw=0.3)
    ax1.set_xlabel("optimality gap (J_used - J_ref) / J_ref [%] (floor 1e-7 %)")
    ax2.set_xlabel("re-plan wall time [ms]")
    ax1.legend(fontsize=7)
    fig.suptitle(f"used plans against reference solves (load average "
                 f"{os.getloadavg()[0]:.1f})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="runs of each case (default 1)")
    parser.add_argument("--paper", action="store_true", help="the paper's four cases only")
    parser.add_argument("--case", action="append", default=[], help="only this case (repeatable)")
    parser.add_argument("--independent", action="store_true",
                        help="also SciPy's minimize as a reference solver (slow)")
    parser.add_argument("--figure", help="write the gap and latency distributions here (PNG)")
    parser.add_argument("--numerics", choices=("both", "portable", "native"), default="both",
                        help="the numerics profile(s) measured (default both)")
    args = parser.parse_args()
    if args.numerics == "both":
        return _both_profiles()
    cases = PAPER_CASES if args.paper else PAPER_CASES + LIBRARY_CASES
    if args.case:
        cases = [c for c in PAPER_CASES + LIBRARY_CASES if c.name in args.case]
    all_wall, all_cpu, all_evals, all_gaps, missed, rows = [], [], [], [], [], []
    t0 = time.perf_counter()
    loads = [os.getloadavg()[0]]
    print(f"{'case':15s} {'re-plans':>8s}  {'error':>16s}  v max   time in modes")
    for case in cases:
        wall, cpu, evals, plans = [], [], [], []
        for _ in range(args.repeat):
            res = run_closed_loop(case, record_plans=True)
            wall += res.replan_times
            cpu += res.replan_cpu_times
            evals += res.replan_evaluations
            plans += res.plans
        loads.append(os.getloadavg()[0])
        t_ref = time.perf_counter()
        refs = [reference_gap(p, independent=args.independent) for p in plans]
        gaps = np.array([g for g, _ in refs])
        n_loose = sum(1 for g, own in refs if not own and math.isfinite(g))
        t_ref = time.perf_counter() - t_ref
        all_wall += wall
        all_cpu += cpu
        all_evals += evals
        all_gaps += gaps.tolist()
        rows.append((case.name, gaps[np.isfinite(gaps)], wall))
        dist, dth = res.final_error(case.goal_state())
        modes = ", ".join(f"{k} {v:.2f} s" for k, v in res.mode_time.items() if v > 0.0)
        print(f"{case.name:15s} {len(res.replan_times):8d}  {dist * 100:6.2f} cm "
              f"{math.degrees(dth):5.2f} deg  {res.state[:, 3].max():.3f}  {modes}"
              + ("" if res.done else "  (not done)"))
        print(f"{'':15s} wall {_stats(wall)} | cpu {_stats(cpu)} | evaluations "
              f"median {np.median(evals):.0f} max {max(evals):.0f}")
        g = gaps[np.isfinite(gaps)] * 100.0
        print(f"{'':15s} gap of {len(plans)} used plans: median {np.median(g):.2g} %  "
              f"p95 {np.percentile(g, 95):.2g} %  max {g.max():.2g} %  (min {g.min():.2g} %; "
              f"{n_loose} against the programme without its margin, "
              f"{len(plans) - g.size} without a feasible reference; references "
              f"{t_ref:.1f} s; load average {loads[-1]:.1f})")
        if not (np.median(wall) <= MEDIAN_GOAL and max(wall) <= MAX_GOAL):
            missed.append(f"{case.name} (latency)")
        if not (g.size == len(plans) and np.median(g) <= GAP_GOALS[0]
                and np.percentile(g, 95) <= GAP_GOALS[1] and g.max() <= GAP_GOALS[2]):
            missed.append(f"{case.name} (gap)")
    g = np.asarray(all_gaps) * 100.0
    g = g[np.isfinite(g)]
    print(f"all {len(all_wall)} re-plans: wall {_stats(all_wall)}")
    print(f"{'':{len(str(len(all_wall))) + 15}s}cpu  {_stats(all_cpu)}  evaluations median "
          f"{np.median(all_evals):.0f} max {max(all_evals):.0f}")
    print(f"all {g.size} used plans: gap median {np.median(g):.2g} %  p95 "
          f"{np.percentile(g, 95):.2g} %  max {g.max():.2g} %")
    print(f"(total {time.perf_counter() - t0:.1f} s; OPENBLAS_NUM_THREADS=1; "
          f"load average {min(loads):.1f}-{max(loads):.1f})")
    print(f"goals per case (gap median <= {GAP_GOALS[0]:g} %, p95 <= {GAP_GOALS[1]:g} %, "
          f"max <= {GAP_GOALS[2]:g} %; latency median <= {MEDIAN_GOAL * 1e3:g} ms, max <= "
          f"{MAX_GOAL * 1e3:g} ms, wall, quiet machine):",
          "met" if not missed else f"NOT met for {', '.join(missed)}")
    if args.figure:
        _figure(args.figure, rows)
        print(f"figure: {args.figure}")
    print("numerics " + json.dumps({
        "profile": numerics_summary(numerics_record()), "missed": missed,
        **{f"{kind}_{stat}_ms": round(float(f(np.asarray(v)) * 1e3), 3)
           for kind, v in (("wall", all_wall), ("cpu", all_cpu))
           for stat, f in (("median", np.median), ("max", np.max))}}))
    return 0


def _both_profiles() -> int:
    """This script once per profile, each in a process of its own; then the comparison."""
    argv = [a for a in sys.argv[1:] if not a.startswith("--numerics")]
    found = {}
    for profile, env in (("portable", None), ("native", native_env())):
        print(f"== WALKASSIST_NUMERICS={profile}", flush=True)
        done = subprocess.run([sys.executable, __file__, *argv, "--numerics", profile],
                              env=env, capture_output=True, text=True, check=True)
        lines = done.stdout.splitlines()
        print("\n".join(line for line in lines if not line.startswith("numerics ")))
        found[profile] = json.loads(next(line for line in lines
                                         if line.startswith("numerics "))[len("numerics "):])
    print("== portable vs native, all re-plans (ms)")
    for profile, f in found.items():
        print(f"{profile:9s} wall median {f['wall_median_ms']:6.2f} max {f['wall_max_ms']:6.2f} | "
              f"cpu median {f['cpu_median_ms']:6.2f} max {f['cpu_max_ms']:6.2f} | {f['profile']}")
    p, n = found["portable"], found["native"]
    print(f"portable / native: cpu median x{p['cpu_median_ms'] / n['cpu_median_ms']:.2f}, "
          f"max x{p['cpu_max_ms'] / n['cpu_max_ms']:.2f}; "
          f"load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
