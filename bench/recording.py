"""Cost of logging every signal to MCAP on ``paper-flat-16`` (issue 5).

Runs the scenario without any observer, then with :class:`McapObserver`, alternately
(``--repeat`` pairs), and prints

- the wall time of each run and the overhead of logging (logged / bare - 1),
- the time spent inside the observer's callbacks as a share of the logged run's wall
  time (measured within one run, so it does not suffer from the noise between runs),
- the file size per simulated minute, and that of the step data alone (chunks and their
  message indexes: what grows with the run; the schemas, channels and metadata, about
  50 kB, are written once, so a longer run comes nearer to this figure).

Goals: overhead <= 10 % of the run's wall time; < 2 MB per simulated minute.

Usage: ``python bench/recording.py [--scenario paper-flat-16] [--repeat 2] [--fmu-dir DIR]``
(``make bench`` builds the FMUs first). On a shared machine the between-run figure is
noisy; the in-run share is the one to trust.
"""

from __future__ import annotations

import os
import sys

# This file is named after its subject, which shadows the standard library's `logging`
# for everything imported below: take the script's folder off the import path first.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

import argparse  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from mcap.reader import make_reader  # noqa: E402

from walkassist.cosim import run_scenario  # noqa: E402
from walkassist.cosim.mcap_log import McapObserver  # noqa: E402
from walkassist.cosim.observer import Observer  # noqa: E402


class _Timed(Observer):
    """Forwards every event to ``inner`` and adds up the wall time spent in it [s]."""

    def __init__(self, inner: Observer) -> None:
        self.inner = inner
        self.seconds = 0.0

    def _call(self, name, *args):
        t0 = time.perf_counter()
        try:
            return getattr(self.inner, name)(*args)
        finally:
            self.seconds += time.perf_counter() - t0

    def simulation_initialized(self, view, time_ns):
        self._call("simulation_initialized", view, time_ns)

    def step_complete(self, view, step_size_ns, time_ns):
        self._call("step_complete", view, step_size_ns, time_ns)

    def event_logged(self, time_ns, level, source, message):
        self._call("event_logged", time_ns, level, source, message)

    def simulation_ended(self, view, time_ns, error):
        self._call("simulation_ended", view, time_ns, error)

    def close(self):
        self._call("close")


def _step_data_bytes(path: Path) -> int:
    """Bytes of the chunks and their message indexes of a recording."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sum(c.chunk_length + c.message_index_length for c in summary.chunk_indexes)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-flat-16")
    parser.add_argument("--repeat", type=int, default=2, help="pairs of runs (default 2)")
    parser.add_argument("--fmu-dir", default=None)
    parser.add_argument("--stop-time", type=float, default=None, help="[s]")
    parser.add_argument("--zstd-level", type=int, default=None,
                        help="chunk compression level (default: the observer's)")
    parser.add_argument("--digits", type=int, default=None,
                        help="significant digits (default: the observer's; 0 = exact)")
    args = parser.parse_args(argv)

    bare, logged, shares, sizes, data_sizes = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            t0 = time.perf_counter()
            run_scenario(args.scenario, fmu_dir=args.fmu_dir, stop_time=args.stop_time)
            bare.append(time.perf_counter() - t0)

            path = Path(tmp) / f"run{k}.mcap"
            options = {}
            if args.zstd_level is not None:
                options["zstd_level"] = args.zstd_level
            if args.digits is not None:
                options["significant_digits"] = args.digits or None
            timed = _Timed(McapObserver(path, command_line=["bench/recording.py"], **options))
            t0 = time.perf_counter()
            result = run_scenario(args.scenario, fmu_dir=args.fmu_dir,
                                  stop_time=args.stop_time, observers=(timed,))
            wall = time.perf_counter() - t0
            logged.append(wall)
            shares.append(timed.seconds / wall)
            sizes.append(path.stat().st_size / (result.end_time / 60.0))
            data_sizes.append(_step_data_bytes(path) / (result.end_time / 60.0))
            print(f"pair {k + 1}: bare {bare[-1]:.2f} s, logged {wall:.2f} s, "
                  f"in observer {timed.seconds:.3f} s ({100 * shares[-1]:.1f} %), "
                  f"{path.stat().st_size / 1e6:.3f} MB for {result.end_time:.2f} s simulated, "
                  f"{result.n_steps} steps", flush=True)

    overhead = statistics.median(logged) / statistics.median(bare) - 1.0
    share = statistics.median(shares)
    size = statistics.median(sizes) / 1e6
    print(f"{args.scenario}: logging overhead {100 * overhead:+.1f} % between runs "
          f"(median of {args.repeat}), {100 * share:.1f} % of the logged run's wall time "
          f"inside the observer; {size:.3f} MB per simulated minute "
          f"({statistics.median(data_sizes) / 1e6:.3f} of step data)")
    ok = share <= 0.10 and size < 2.0
    print("goals (<= 10 % in the observer, < 2 MB/min):", "met" if ok else "NOT met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
