"""Re-planning latency of the controller over the paper's cases and the scenario library.

Runs the in-process closed loop (controller model and walker model, no FMI) of each
case of paper section VI and of the scenario library (corridors of 100 m, 300 m and
2 km, a U-turn, a weak user on a steep hill, a downhill walk, a sharp final heading, a
start at rest: ``LIBRARY_CASES``) at the controller's defaults, and prints per case and
over all the wall time and the CPU time of every re-planning cascade (passive ->
passive with free heading -> active, verification included): median, 95th percentile
and maximum, the evaluations it did (as the controller's ``evaluation_budget`` counts
them: the deterministic measure of its work), with the outcome (goal error, time in
each mode, largest speed). Goal: median <= 2 ms and max <= 20 ms (wall) for every case.

Small-matrix numerics run with one BLAS thread (set here before numpy loads). Wall
times on a shared machine include waiting for a core; the CPU time does not.

Usage: ``python bench/planner.py [--repeat N] [--paper] [--case NAME ...]``
(``--paper``: the paper's four cases only, a few seconds; the library's 2 km corridor
alone is 20 000 re-plans.)
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from walkassist.models.controller.closed_loop import (LIBRARY_CASES, PAPER_CASES,  # noqa: E402
                                                      run_closed_loop)

MEDIAN_GOAL, MAX_GOAL = 2e-3, 20e-3  # [s], wall, per case


def _stats(values_s) -> str:
    ms = np.asarray(values_s) * 1e3
    return (f"median {np.median(ms):6.2f}  p95 {np.percentile(ms, 95):6.2f}  "
            f"max {ms.max():6.2f} ms")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="runs of each case (default 1)")
    parser.add_argument("--paper", action="store_true", help="the paper's four cases only")
    parser.add_argument("--case", action="append", default=[], help="only this case (repeatable)")
    args = parser.parse_args()
    cases = PAPER_CASES if args.paper else PAPER_CASES + LIBRARY_CASES
    if args.case:
        cases = [c for c in PAPER_CASES + LIBRARY_CASES if c.name in args.case]
    all_wall, all_cpu, all_evals, missed = [], [], [], []
    t0 = time.perf_counter()
    print(f"{'case':15s} {'re-plans':>8s}  {'error':>16s}  v max   time in modes")
    for case in cases:
        wall, cpu, evals = [], [], []
        for _ in range(args.repeat):
            res = run_closed_loop(case)
            wall += res.replan_times
            cpu += res.replan_cpu_times
            evals += res.replan_evaluations
        all_wall += wall
        all_cpu += cpu
        all_evals += evals
        dist, dth = res.final_error(case.goal_state())
        modes = ", ".join(f"{k} {v:.2f} s" for k, v in res.mode_time.items() if v > 0.0)
        print(f"{case.name:15s} {len(res.replan_times):8d}  {dist * 100:6.2f} cm "
              f"{math.degrees(dth):5.2f} deg  {res.state[:, 3].max():.3f}  {modes}"
              + ("" if res.done else "  (not done)"))
        print(f"{'':15s} wall {_stats(wall)} | cpu {_stats(cpu)} | evaluations "
              f"median {np.median(evals):.0f} max {max(evals):.0f}")
        if not (np.median(wall) <= MEDIAN_GOAL and max(wall) <= MAX_GOAL):
            missed.append(case.name)
    print(f"all {len(all_wall)} re-plans: wall {_stats(all_wall)}")
    print(f"{'':{len(str(len(all_wall))) + 15}s}cpu  {_stats(all_cpu)}  evaluations median "
          f"{np.median(all_evals):.0f} max {max(all_evals):.0f}")
    print(f"(total {time.perf_counter() - t0:.1f} s; OPENBLAS_NUM_THREADS=1; "
          f"load average {os.getloadavg()[0]:.1f})")
    print(f"goal (median <= {MEDIAN_GOAL * 1e3:g} ms, max <= {MAX_GOAL * 1e3:g} ms, wall, per "
          "case):", "met" if not missed else f"NOT met for {', '.join(missed)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
