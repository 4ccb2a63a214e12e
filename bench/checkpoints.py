"""Cost of checkpoints (``--checkpoint-every``) and the gain of branching a study from one
(issue 23).

``run`` (default): ``paper-flat-16`` with the application's MCAP logger, without and with
a checkpoint every simulated second, alternately (``--repeat`` pairs). Prints the wall
time of each run, the overhead (of the fastest run of each kind and of the medians), and
the time spent taking and storing the checkpoints (``Execution.checkpoint`` and the
logger's ``checkpoint_saved``, timed within the run, so free of the noise between runs)
as a share of that run's wall time, with the checkpoints' size. Goal: <= 5 %.

``study``: a study of ``corridor-100`` whose ``--variants`` variants each override the
user's push (12 to 20 N) from ``--at`` seconds on, run through ``run_study`` (Dask,
``--workers``) once from 0 s and once branched from the checkpoint at ``--at`` of a base
run (``from = "BASE.mcap@T"``; the base run is timed apart); prints both wall times and
their ratio. Goal: branched >= 3x faster (20 variants at 90 s).

Usage: ``python bench/checkpoints.py [run|study] [--repeat 5] [--fmu-dir DIR]
[--variants 20] [--at 90] [--workers 2]`` (``make bench`` builds the FMUs first).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from walkassist.app import run_scenario  # noqa: E402
from walkassist.app.visualisation import walk_assist_logger  # noqa: E402
from walkassist.cosim.execution import Execution  # noqa: E402
from walkassist.cosim.observer.mcap_log import McapObserver  # noqa: E402


class _Clock:
    """Adds up the wall time spent in the wrapped methods [s]."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.calls = 0
        self.bytes = 0

    def wrap(self, cls, name):
        original = getattr(cls, name)
        clock = self

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                out = original(*args, **kwargs)
            finally:
                clock.seconds += time.perf_counter() - t0
            if name == "checkpoint":
                clock.calls += 1
                clock.bytes += len(out.master) + sum(map(len, out.states.values()))
            return out
        setattr(cls, name, timed)
        return original


def bench_run(args) -> None:
    clock = _Clock()
    clock.wrap(Execution, "checkpoint")
    clock.wrap(McapObserver, "checkpoint_saved")
    walls = {None: [], 1.0: []}
    shares = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            for every in (None, 1.0):
                clock.seconds, clock.calls, clock.bytes = 0.0, 0, 0
                t0 = time.perf_counter()
                r = run_scenario(args.scenario, fmu_dir=args.fmu_dir, checkpoint_every=every,
                                 observers=[walk_assist_logger(Path(tmp) / f"{i}.mcap")])
                wall = time.perf_counter() - t0
                walls[every].append(wall)
                if every is not None:
                    shares.append(clock.seconds / wall)
                    per = clock.seconds / max(clock.calls, 1) * 1e3
                    print(f"run {i}: {wall:.3f} s with {clock.calls} checkpoints "
                          f"({per:.2f} ms and {clock.bytes / max(clock.calls, 1) / 1e3:.1f} kB "
                          f"each, {100 * shares[-1]:.2f} % of the run)")
                else:
                    print(f"run {i}: {wall:.3f} s without checkpoints ({r.end_time:.2f} s "
                          "simulated)")
    best = min(walls[1.0]) / min(walls[None]) - 1
    median = statistics.median(walls[1.0]) / statistics.median(walls[None]) - 1
    print(f"{args.scenario}, --checkpoint-every 1, {args.repeat} pairs: overhead "
          f"{100 * best:+.1f} % (fastest), {100 * median:+.1f} % (medians); time in "
          f"checkpoints {100 * statistics.median(shares):.2f} % of the run (median, in-run; "
          f"goal <= 5 %)")


def bench_study(args) -> None:
    """The same study of ``--variants`` variants, from 0 s and branched at ``--at``."""
    from walkassist.cosim.observer.mcap_log import WallClock
    from walkassist.sweep.study import read_study, run_study

    fmu_dir = os.path.abspath(args.fmu_dir or "build/fmus")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        base = run_scenario(args.study_scenario, fmu_dir=fmu_dir, checkpoint_every=1.0,
                            observers=[walk_assist_logger(tmp / "base.mcap",
                                                          wall_clock=WallClock.OMIT)])
        base_wall = time.perf_counter() - t0
        print(f"base run: {args.study_scenario}, {base.end_time:.2f} s simulated, "
              f"{base_wall:.1f} s wall, a checkpoint every second")
        lo, hi = 12.0, 20.0
        values = [round(lo + (hi - lo) * i / max(args.variants - 1, 1), 6)
                  for i in range(args.variants)]
        walls = {}
        for branch in (False, True):
            text = (f'[study]\nname = "bench"\nscenario = "{args.study_scenario}"\n'
                    f'fmu_dir = "{fmu_dir}"\n'
                    + (f'from = "base.mcap@{args.at:g}"\n' if branch else "")
                    + f'\n[[manipulator]]\nname = "push"\ntype = "override"\n'
                    f'target = "human.F"\nvalue = 16.0\nstart = {args.at:g}\n'
                    f'\n[[axes]]\nmanipulator = "push.value"\nvalues = {values}\n')
            path = tmp / f"study-{int(branch)}.toml"
            path.write_text(text)
            study = read_study(path)
            t0 = time.perf_counter()
            result = run_study(study, tmp / f"out-{int(branch)}", workers=args.workers,
                               progress=False)
            walls[branch] = time.perf_counter() - t0
            failed = [r for r in result.rows if r["status"] != "ok"]
            print(f"{'branched at ' + format(args.at, 'g') + ' s' if branch else 'from 0 s'}: "
                  f"{len(result.rows)} runs ({len(failed)} failed) in {walls[branch]:.1f} s "
                  f"wall ({args.workers} workers)")
    print(f"{args.variants}-variant study of {args.study_scenario}: branched at "
          f"{args.at:g} s {walls[False] / walls[True]:.2f}x faster than from 0 s "
          f"(goal >= 3x; the base run, {base_wall:.1f} s, not counted)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", nargs="?", choices=("run", "study"), default="run")
    parser.add_argument("--scenario", default="paper-flat-16")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--fmu-dir", default=None)
    parser.add_argument("--variants", type=int, default=20)
    parser.add_argument("--at", type=float, default=90.0)
    parser.add_argument("--study-scenario", default="corridor-100")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    if args.part == "run":
        bench_run(args)
    else:
        bench_study(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
