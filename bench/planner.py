"""Re-planning latency of the controller over the paper's four closed loops.

Runs the in-process closed loop (controller model and walker model, no FMI) of each
case of paper section VI and prints the wall time and the CPU time of every
re-planning cascade (passive -> passive with free heading -> active, verification
included): median, 95th percentile and maximum. Goal: median <= 3 ms, max <= 30 ms.

Small-matrix numerics run with one BLAS thread (set here before numpy loads). Wall
times on a shared machine include waiting for a core; the CPU time does not.

With ``--extra`` it also runs two cases that need the active mode (steep hill h = 0.5 m
with f_m = 4 N; goal heading 2.2 rad with f_m = 2 N); they are not part of the goal.

Usage: ``python bench/planner.py [--repeat N] [--extra]``
"""

from __future__ import annotations

import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from walkassist.models.controller.closed_loop import (PAPER_CASES, PaperCase,  # noqa: E402
                                                      run_closed_loop)
from walkassist.models.controller.mpc import ControllerSettings, Goal  # noqa: E402


def _stats(values_s) -> str:
    ms = np.asarray(values_s) * 1e3
    return (f"median {np.median(ms):6.2f}  p95 {np.percentile(ms, 95):6.2f}  "
            f"max {ms.max():6.2f} ms")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="runs of each case (default 1)")
    parser.add_argument("--extra", action="store_true",
                        help="also run two cases that need the active mode")
    args = parser.parse_args()
    goal = Goal()
    all_wall, all_cpu = [], []
    t0 = time.perf_counter()
    print(f"{'case':9s} {'re-plans':>8s}  {'error':>16s}  time in modes")
    for case in PAPER_CASES:
        for _ in range(args.repeat):
            res = run_closed_loop(case)
            all_wall += res.replan_times
            all_cpu += res.replan_cpu_times
        dist, dth = res.final_error(goal)
        modes = ", ".join(f"{k} {v:.2f} s" for k, v in res.mode_time.items() if v > 0.0)
        print(f"{case.name:9s} {len(res.replan_times):8d}  {dist * 100:6.2f} cm "
              f"{math.degrees(dth):5.2f} deg  {modes}")
        print(f"{'':9s} wall {_stats(res.replan_times)} | cpu {_stats(res.replan_cpu_times)}")
    print(f"all {len(all_wall)} re-plans: wall {_stats(all_wall)}")
    print(f"{'':{len(str(len(all_wall))) + 15}s}cpu  {_stats(all_cpu)}")
    print(f"(total {time.perf_counter() - t0:.1f} s; OPENBLAS_NUM_THREADS=1)")
    ok = np.median(all_wall) <= 3e-3 and max(all_wall) <= 30e-3
    print("goal (median <= 3 ms, max <= 30 ms, wall):", "met" if ok else "NOT met")
    if args.extra:
        print("extra cases (not part of the goal):")
        extra = ((PaperCase("steep-4", 4.0, hill_height=0.5), None),
                 (PaperCase("turn-2", 2.0), ControllerSettings(goal=Goal(6.0, 6.0, 2.2, 1.0))))
        for case, settings in extra:
            res = run_closed_loop(case, settings=settings)
            dist, dth = res.final_error(settings.goal if settings else goal)
            modes = ", ".join(f"{k} {v:.2f} s" for k, v in res.mode_time.items() if v > 0.0)
            print(f"{case.name:9s} {len(res.replan_times):8d}  {dist * 100:6.2f} cm "
                  f"{math.degrees(dth):5.2f} deg  {modes}")
            print(f"{'':9s} wall {_stats(res.replan_times)} | cpu {_stats(res.replan_cpu_times)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
