"""Cost of logging every signal to MCAP on ``paper-flat-16`` (issue 5).

Runs the scenario without any observer, then with the application's MCAP logger
(:func:`walkassist.app.visualisation.walk_assist_logger`: the master's logger with the
walker's Foxglove topics), alternately
(``--repeat`` pairs), and prints

- the wall time of each run and the overhead of logging (logged / bare - 1, of the
  fastest run of each kind and of the medians),
- the time spent in the observer (its construction and its callbacks) as a share of the
  logged run's wall time (measured within one run, so it does not suffer from the noise
  between runs), and the CPU time of the master's thread in it (which a loaded machine,
  which stretches wall times, disturbs less),
- the file size per simulated minute, and that of the step data alone (chunks and their
  message indexes: what grows with the run; the schemas, channels and metadata, written
  once per file, are the rest, so a longer run comes nearer to this figure).

Goals: logging costs <= 10 % of the run's wall time; < 2 MB per simulated minute.

Usage: ``python bench/recording.py [--scenario paper-flat-16] [--repeat 5] [--fmu-dir DIR]
[--digits N] [--zstd-level L]`` (``make bench`` builds the FMUs first). On a shared
machine the between-run figures are noisy; the in-run share is the one to trust.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

from mcap.reader import make_reader  # noqa: E402

from walkassist.app import run_scenario  # noqa: E402
from walkassist.app.visualisation import walk_assist_logger  # noqa: E402
from walkassist.cosim.observer import Observer  # noqa: E402


class _Timed(Observer):
    """Forwards every event to ``inner`` and adds up the wall time spent in it [s], and
    the CPU time of this thread in it [s] (which a loaded machine disturbs less)."""

    def __init__(self, inner: Observer) -> None:
        self.inner = inner
        self.seconds = 0.0
        self.cpu_seconds = 0.0

    def _call(self, name, *args):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return getattr(self.inner, name)(*args)
        finally:
            self.seconds += time.perf_counter() - t0
            self.cpu_seconds += time.thread_time() - c0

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
    parser.add_argument("--repeat", type=int, default=5, help="pairs of runs (default 5)")
    parser.add_argument("--fmu-dir", default=None)
    parser.add_argument("--stop-time", type=float, default=None, help="[s]")
    parser.add_argument("--zstd-level", type=int, default=None,
                        help="chunk compression level (default: the observer's)")
    parser.add_argument("--digits", type=int, default=None,
                        help="significant digits (default: the observer's; 0 = exact)")
    args = parser.parse_args(argv)

    bare, logged, shares, sizes, data_sizes = [], [], [], [], []
    bare_cpu, logged_cpu, inside_cpu = [], [], []
    options = {}
    if args.zstd_level is not None:
        options["zstd_level"] = args.zstd_level
    if args.digits is not None:
        options["significant_digits"] = args.digits or None

    def run_bare():
        t0, c0 = time.perf_counter(), time.process_time()
        run_scenario(args.scenario, fmu_dir=args.fmu_dir, stop_time=args.stop_time)
        bare.append(time.perf_counter() - t0)
        bare_cpu.append(time.process_time() - c0)

    def run_logged(path):
        # the observer's construction counts, in it and in all
        t0, c0, tc0 = time.perf_counter(), time.process_time(), time.thread_time()
        timed = _Timed(walk_assist_logger(path, command_line=["bench/recording.py"],
                                          **options))
        timed.seconds = time.perf_counter() - t0
        timed.cpu_seconds = time.thread_time() - tc0
        result = run_scenario(args.scenario, fmu_dir=args.fmu_dir,
                              stop_time=args.stop_time, observers=(timed,))
        logged.append(time.perf_counter() - t0)
        logged_cpu.append(time.process_time() - c0)
        shares.append(timed.seconds / logged[-1])
        inside_cpu.append(timed.cpu_seconds)
        sizes.append(path.stat().st_size / (result.end_time / 60.0))
        data_sizes.append(_step_data_bytes(path) / (result.end_time / 60.0))
        return result, timed.seconds

    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            path = Path(tmp) / f"run{k}.mcap"
            if k % 2:  # alternate which goes first, against drifts of the machine
                result, inside = run_logged(path)
                run_bare()
            else:
                run_bare()
                result, inside = run_logged(path)
            print(f"pair {k + 1}: bare {bare[-1]:.2f} s, logged {logged[-1]:.2f} s, "
                  f"in observer {inside:.3f} s ({100 * shares[-1]:.1f} %; "
                  f"CPU {1e3 * inside_cpu[-1]:.1f} ms), "
                  f"{path.stat().st_size / 1e6:.3f} MB for {result.end_time:.2f} s simulated, "
                  f"{result.n_steps} steps", flush=True)

    overhead = statistics.median(logged) / statistics.median(bare) - 1.0
    overhead_best = min(logged) / min(bare) - 1.0
    overhead_cpu = min(logged_cpu) / min(bare_cpu) - 1.0
    share = statistics.median(shares)
    size = statistics.median(sizes) / 1e6
    print(f"{args.scenario}: logged runs {100 * overhead_best:+.1f} % (fastest of each) "
          f"and {100 * overhead:+.1f} % (medians) slower than bare ones over {args.repeat} "
          f"pairs ({100 * overhead_cpu:+.1f} % in CPU time, fastest of each); "
          f"{100 * share:.1f} % of the logged run's wall time inside the observer "
          f"(median; its CPU time: {1e3 * statistics.median(inside_cpu):.1f} ms median, "
          f"{1e3 * min(inside_cpu):.1f} ms least); {size:.3f} MB per simulated minute "
          f"({statistics.median(data_sizes) / 1e6:.3f} of step data)")
    ok = share <= 0.10 and size < 2.0
    print("goals (<= 10 % in the observer, < 2 MB/min):", "met" if ok else "NOT met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
