"""Benchmark of isolated components (``cosim/isolation/master.py``, issue 12).

Prints three figures:

1. the round trip of one isolated step of a small C FMU (set its input, ``doStep``, get
   its output): median and 90th percentile [us] over ``--calls`` steps, next to the same
   calls in process. Goal: median <= 30 us.
2. ``paper-flat-16`` with walker, human and controller all isolated vs in process: the
   wall time of the whole ``run_scenario`` call (loading, workers' start included) and of
   the stepping alone (``RunResult.wall_time``), median of ``--repeat`` alternating
   pairs, and the ratio of the fastest run of each (the least disturbed by other work
   on a shared machine). Goal: <= 1.3x.
3. a Jacobi system of two C FMUs that each burn ~1 ms of CPU per step: wall time in
   process vs both isolated (which step at once), and the workers' CPU time per second
   of wall time (how much they overlapped). Goal: >= 1.7x faster isolated.

    .venv/bin/python bench/isolation.py [--fmu-dir build/fmus] [--repeat 5]
                                        [--calls 20000] [--jacobi-steps 400]
                                        [--pollute-mb 4]

The C FMUs are built with gcc by ``tests/support/cfmu.py``. Timings on a shared machine
are noisy: the figures are medians; the load average is printed with them, and whether
the CPU wake-up latency request holds (root; ``WALKASSIST_CPU_LATENCY=off`` measures
without it).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "support"))

from cfmu import CModel, CVar, build_fmu  # noqa: E402

from walkassist.app import run_scenario  # noqa: E402
from walkassist.cosim import run_system  # noqa: E402
from walkassist.cosim.isolation import cpu_latency  # noqa: E402
from walkassist.cosim.fmi.importer import load_slave  # noqa: E402
from walkassist.cosim.isolation.master import Isolation, load_isolated_slave  # noqa: E402
from walkassist.cosim.ssp.system import Component, Connection, System, VariableId  # noqa: E402

ALL = Isolation(isolate=("all",))
NONE = Isolation(in_process=("all",))


def round_trip(folder: Path, calls: int, pollute_mb: int = 0) -> dict[str, tuple[float, float]]:
    """Median and p90 [us] of set input + doStep + get output, per loader; with
    ``pollute_mb``, the master writes that many MB of memory between steps (as a master
    that steps other components does: the caches hold the step's code no more)."""
    fmu = build_fmu(CModel("gain", (CVar("u", causality="input", start=0.0),
                                    CVar("y", causality="output", start=0.0)),
                           step="V(y) = 2.0 * V(u);", dependencies={"y": []}), folder)
    out = {}
    junk = bytearray(pollute_mb << 20)
    zeros = bytes(len(junk) // 64)  # one byte for each 64-byte cache line
    for label, loader in (("in process", load_slave), ("isolated", load_isolated_slave)):
        with loader("gain", fmu, unpack_dir=str(folder / label)) as slave:
            u, y = slave.block(["u"], "Real"), slave.block(["y"], "Real")
            slave.enter_initialization(0.0)
            slave.exit_initialization()
            y.read()
            times = []
            pc = time.perf_counter_ns
            for k in range(calls):
                if pollute_mb:
                    junk[k % 64::64] = zeros
                t0 = pc()
                u.values[0] = k
                u.write()
                slave.do_step(k * 0.01, 0.01)
                y.read()
                times.append(pc() - t0)
            assert y.values[0] == 2.0 * (calls - 1)
        times.sort()
        out[label] = (statistics.median(times) / 1e3, times[int(0.9 * len(times))] / 1e3)
    return out


def paper(fmu_dir: str | None, repeat: int) -> dict[str, list[tuple[float, float]]]:
    """(whole call, stepping) wall times [s] of paper-flat-16, per setting."""
    run_scenario("paper-flat-16", fmu_dir=fmu_dir, stop_time=0.1)  # imports, caches
    out: dict[str, list] = {"in process": [], "isolated": []}
    for _ in range(repeat):
        for label, iso in (("in process", NONE), ("isolated", ALL)):
            t0 = time.perf_counter()
            r = run_scenario("paper-flat-16", fmu_dir=fmu_dir, isolation=iso)
            out[label].append((time.perf_counter() - t0, r.wall_time))
            assert r.reached_goal
    return out


def _burner(name: str, iterations: int) -> CModel:
    """A component whose doStep burns ``iterations`` rounds of arithmetic (~1 ms)."""
    step = (f"volatile double acc = V(u); for (long i = 0; i < {iterations}L; ++i) "
            "acc = acc * 0.999999 + 1e-9; V(y) = 0.5 * V(u) + 1.0 + 0.0 * acc;")
    return CModel(name, (CVar("u", causality="input", start=0.0),
                         CVar("y", causality="output", start=0.0)),
                  step=step, dependencies={"y": []})


def _calibrate(folder: Path) -> int:
    """Iterations of :func:`_burner` for ~1 ms per doStep on this machine."""
    fmu = build_fmu(_burner("calib", 200_000), folder)
    with load_slave("calib", fmu, unpack_dir=str(folder / "calib")) as slave:
        slave.enter_initialization(0.0)
        slave.exit_initialization()
        best = min(_timed(slave.do_step, 0.0, 0.01) for _ in range(20))
    return max(1000, int(200_000 * 1e-3 / best))


def _timed(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def jacobi(folder: Path, steps: int, repeat: int) -> tuple[int, dict[str, list[float]]]:
    """Wall times [s] of the two-burner Jacobi system, per setting."""
    iterations = _calibrate(folder)
    a = build_fmu(_burner("burn_a", iterations), folder)
    b = build_fmu(_burner("burn_b", iterations), folder)
    v = VariableId
    system = System("burners", str(folder), (Component("a", str(a)), Component("b", str(b))),
                    (Connection(v("a", "y"), v("b", "u")), Connection(v("b", "y"), v("a", "u"))),
                    (), stop_time=steps * 0.01, step_size=0.01, algorithm="jacobi")
    out: dict[str, list] = {"in process": [], "isolated": [], "overlap": []}
    finals = {}
    for _ in range(repeat):
        for label, iso in (("in process", NONE), ("isolated", ALL)):
            c0 = os.times()
            t0 = time.perf_counter()
            r = run_system(system, isolation=iso)
            wall = time.perf_counter() - t0
            c1 = os.times()
            out[label].append(wall)
            finals[label] = r.final
            if iso is ALL:  # CPU time of the (reaped) workers per second of wall time
                out["overlap"].append((c1.children_user - c0.children_user
                                       + c1.children_system - c0.children_system) / wall)
    assert finals["in process"] == finals["isolated"]
    return iterations, out


def _print_round_trip(rt: dict, calls: int, pollute_mb: int = 0) -> None:
    polluted = f", {pollute_mb} MB written between steps" if pollute_mb else ""
    for label, (med, p90) in rt.items():
        print(f"one step (set input, doStep, get output), {label}: median {med:.1f} us, "
              f"p90 {p90:.1f} us ({calls} steps{polluted})")
    print(f"  isolated round trip median {rt['isolated'][0]:.1f} us (goal <= 30 us)")


def _print_paper(runs: dict, repeat: int) -> None:
    whole = {k: statistics.median(x[0] for x in v) for k, v in runs.items()}
    stepping = {k: statistics.median(x[1] for x in v) for k, v in runs.items()}
    for label in runs:
        print(f"paper-flat-16, {label}: whole run {whole[label]:.3f} s, stepping "
              f"{stepping[label]:.3f} s (median of {repeat})")
    print(f"  all isolated / in process: whole run "
          f"{whole['isolated'] / whole['in process']:.2f}x, stepping "
          f"{stepping['isolated'] / stepping['in process']:.2f}x (goal <= 1.3x)")
    best = {k: (min(x[0] for x in v), min(x[1] for x in v)) for k, v in runs.items()}
    print(f"  fastest of each (the runs least disturbed by other work): whole run "
          f"{best['isolated'][0] / best['in process'][0]:.2f}x, stepping "
          f"{best['isolated'][1] / best['in process'][1]:.2f}x")


def _print_jacobi(iterations: int, times: dict, args) -> None:
    med = {k: statistics.median(v) for k, v in times.items()}
    for label in ("in process", "isolated"):
        print(f"Jacobi, two components of ~1 ms per step ({iterations} iterations), "
              f"{args.jacobi_steps} steps, {label}: {med[label]:.3f} s "
              f"(median of {args.repeat})")
    print(f"  isolated speed-up: {med['in process'] / med['isolated']:.2f}x "
          "(goal >= 1.7x); the workers used "
          f"{med['overlap']:.2f} CPU-seconds per second (2.0: both stepped at once all the "
          "time; below: the cores were busy with other work)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default=None)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--jacobi-steps", type=int, default=400)
    parser.add_argument("--pollute-mb", type=int, default=0,
                        help="round trip: also with this many MB of memory written "
                             "between steps (cold caches, as in a run of several components)")
    parser.add_argument("--part", choices=("all", "round-trip", "paper", "jacobi"),
                        default="all", help="run one of the three figures only")
    args = parser.parse_args(argv)
    parts = {"round-trip", "paper", "jacobi"} if args.part == "all" else {args.part}
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores, shared machine)")
    held = cpu_latency.hold()
    cpu_latency.release()
    print("CPU wake-up latency request while isolated components run "
          "(cosim/isolation/cpu_latency.py):",
          "held" if held else f"not held (needs root; {cpu_latency.OPT_OUT}=off turns it off)")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if "round-trip" in parts:
            _print_round_trip(round_trip(folder, args.calls), args.calls)
            if args.pollute_mb:
                calls = max(1, args.calls // 5)
                _print_round_trip(round_trip(folder, calls, args.pollute_mb), calls,
                                  args.pollute_mb)
        if "paper" in parts:
            _print_paper(paper(args.fmu_dir, args.repeat), args.repeat)
        if "jacobi" in parts:
            _print_jacobi(*jacobi(folder, args.jacobi_steps, args.repeat), args)
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
