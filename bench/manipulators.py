"""Benchmark of the signal manipulators (goal: <= 2 us per manipulated signal per step).

1. The master's own cost of one manipulated signal per step, for each manipulator type:
   the chain's ``step_commencing`` plus the algorithm's call of its modifier, driven the
   way the execution drives them (no FMU in the loop), best of ``--repeat``.
2. End to end: ``--scenario`` (default paper-flat-16) for ``--stop-time`` seconds with
   no manipulators and with a delay and a noise stage on each of the controller's nine
   inputs; the difference per manipulated signal per step (noisy: it includes the
   FMUs' variation).

    .venv/bin/python bench/manipulators.py [--fmu-dir build/fmus] [--repeat 5]

Timings on a shared machine are noisy: the best of ``--repeat`` runs is reported.
"""

from __future__ import annotations

import argparse
import time
from array import array

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

from walkassist.app.api import run_scenario  # noqa: E402
from walkassist.cosim.manipulator import SignalChain  # noqa: E402
from walkassist.cosim.scenario import SignalTarget, parse_scenario  # noqa: E402
from walkassist.cosim.ssp.system import VariableId  # noqa: E402

STEP_NS = 10_000_000
TYPES = {
    "delay": {"delay": 0.08},
    "noise": {"distribution": "gaussian", "std": 1.5, "seed": 3},
    "quantize": {"step": 0.5},
    "saturate": {"min": -5.0, "max": 20.0},
    "bias": {"offset": 0.1},
    "gain": {"factor": 1.1},
    "rate-limit": {"rate": 50.0},
    "dropout": {"probability": 0.1, "seed": 1},
    "stuck": {"start": 5.0},
    "override": {"value": 1.0},
}


class _Writer:
    def modify_input(self, variable, modify):
        self.modify = modify

    def log(self, level, source, message):
        pass


def _micro(kinds: list[str], steps: int, repeat: int) -> float:
    """Seconds per step of one signal through a chain of ``kinds``, with the
    execution's ``step_commencing`` and the algorithm's modified-copy loop."""
    tables = []
    for kind in kinds:
        table = {"target": "c.u", "type": kind, **TYPES[kind]}
        tables.append(table)
    sc = parse_scenario({"manipulator": tables})
    assert not sc.problems, sc.problems
    best = float("inf")
    for _ in range(repeat):
        chain = SignalChain(SignalTarget(VariableId("c", "u"), VariableId("s", "y"), STEP_NS,
                                         sc.manipulators))
        writer = _Writer()
        chain.simulation_initializing(writer, 0)
        src, dst = array("d", [1.0]), array("d", [0.0])
        modified = [(dst, 0, src, 0, writer.modify)]
        manipulators = [chain]
        t0 = time.perf_counter()
        for k in range(steps):
            t = k * STEP_NS
            for m in manipulators:
                m.step_commencing(writer, t)
            src[0] = k * 0.001
            for d, i, s, j, modify in modified:
                d[i] = modify(s[j])
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def _baseline(steps: int, repeat: int) -> float:
    """The same loop with an empty manipulator list and a plain copy."""
    best = float("inf")
    for _ in range(repeat):
        src, dst = array("d", [1.0]), array("d", [0.0])
        copies = [(dst, 0, src, 0)]
        manipulators: list = []
        t0 = time.perf_counter()
        for k in range(steps):
            for m in manipulators:
                m.step_commencing(None, k)
            src[0] = k * 0.001
            for d, i, s, j in copies:
                d[i] = s[j]
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="build/fmus")
    parser.add_argument("--scenario", default="paper-flat-16")
    parser.add_argument("--stop-time", type=float, default=4.0)
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    base = _baseline(args.steps, args.repeat)
    print(f"plain copy loop: {base * 1e6:.3f} us/step (subtracted below)")
    print("one manipulated signal, master's cost per step (best of "
          f"{args.repeat} x {args.steps} steps):")
    for kind in TYPES:
        print(f"  {kind:<12} {(_micro([kind], args.steps, args.repeat) - base) * 1e6:6.3f} us")
    chain = ["delay", "noise", "quantize", "saturate"]
    print(f"  {'+'.join(chain)}: "
          f"{(_micro(chain, args.steps, args.repeat) - base) * 1e6:6.3f} us")

    inputs = ["x", "y", "z", "theta", "v", "omega", "alpha", "F"]
    tables = []
    for name in inputs:
        tables.append({"target": f"controller.{name}", "type": "delay", "delay": 0.02})
        tables.append({"target": f"controller.{name}", "type": "noise",
                       "distribution": "gaussian", "std": 1e-9, "seed": 1})
    sc = parse_scenario({"manipulator": tables})
    times = {}
    for label, events in (("none", None), ("delay+noise on 8 inputs", sc)):
        best = float("inf")
        steps = 0
        for _ in range(max(1, args.repeat // 2)):
            r = run_scenario(args.scenario, fmu_dir=args.fmu_dir, stop_time=args.stop_time,
                             events=events)
            best = min(best, r.wall_time)
            steps = r.n_steps
        times[label] = (best, steps)
        print(f"{args.scenario}, {args.stop_time:g} s, manipulators {label}: "
              f"{best:.3f} s wall ({steps} steps)")
    (t0, n), (t1, _n) = times["none"], times["delay+noise on 8 inputs"]
    print(f"end to end: {(t1 - t0) / (n * len(inputs)) * 1e6:+.2f} us per manipulated signal "
          "per step (includes the FMUs' run-to-run variation)")


if __name__ == "__main__":
    main()
