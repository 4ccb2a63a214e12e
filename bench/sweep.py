"""Wall time of a sweep of 8 runs with 1 and with 2 local Dask workers (issue 7).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/sweep.py [--stop-time S] [--runs N]

Each configuration sweeps the same 8 runs of ``paper-flat-16`` (user strength f_m from
9 to 16 N) into a fresh folder, so nothing is skipped. Prints, per worker count, the wall
time of the whole call, the part spent starting the cluster, and the run phase (the
rest); then the speed-up of 2 workers over 1, overall and of the run phase. Goal: run
phase speed-up >= 1.8 on a 2-core machine (a machine shared with other work measures less).

The FMUs come from ``$WALKASSIST_FMU_DIR`` or ``build/fmus`` (``make fmus``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

from walkassist.sweep.study import read_study, run_study

STUDY = """
[study]
name = "bench-sweep"
scenario = "paper-flat-16"
fmu_dir = "{fmu_dir}"
step_size = 0.01
{stop_time}

[[axes]]
variable = "human.f_m"
values = {values}
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=None,
                        help="simulated time per run [s] (default: the scenario's, to the goal)")
    parser.add_argument("--runs", type=int, default=8, help="runs per sweep (default 8)")
    parser.add_argument("--fmu-dir", default=os.environ.get("WALKASSIST_FMU_DIR",
                                                            "build/fmus"))
    args = parser.parse_args(argv)
    fmu_dir = Path(args.fmu_dir).resolve()
    if not (fmu_dir / "walker.fmu").is_file():
        print(f"bench/sweep.py: no FMUs in {fmu_dir}; run 'make fmus'", file=sys.stderr)
        return 2
    values = [9.0 + 7.0 * i / max(args.runs - 1, 1) for i in range(args.runs)]
    stop = "" if args.stop_time is None else f"stop_time = {args.stop_time}"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp, "bench.toml")
        path.write_text(STUDY.format(fmu_dir=fmu_dir, stop_time=stop, values=values))
        study = read_study(path)
        results = {}
        for workers in (1, 2):
            result = run_study(study, Path(tmp, f"out-{workers}"), workers=workers,
                               progress=False)
            failed = len(result.failed)
            run_phase = result.wall_time - result.cluster_time
            results[workers] = (result.wall_time, run_phase)
            per_run = sum(r.get("wall_time_s") or 0.0 for r in result.rows) / len(result.rows)
            cpu = sum(r.get("cpu_time_s") or 0.0 for r in result.rows)
            print(f"workers={workers}: {len(result.rows)} runs ({failed} failed), "
                  f"wall {result.wall_time:.2f} s, cluster start {result.cluster_time:.2f} s, "
                  f"run phase {run_phase:.2f} s, mean run {per_run:.2f} s wall, "
                  f"{cpu / len(result.rows):.2f} s CPU; runs' CPU / run phase "
                  f"{cpu / run_phase:.2f} (cores kept busy)")
    (w1, r1), (w2, r2) = results[1], results[2]
    print(f"speed-up 2 vs 1 workers: overall {w1 / w2:.2f}, run phase {r1 / r2:.2f} "
          f"(goal >= 1.8; {os.cpu_count()} CPUs, load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
