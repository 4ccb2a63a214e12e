"""Benchmark of Model Exchange components (issue 23): VanDerPol as an ME FMU integrated by
the master with CVODE, against ``fmpy.simulate_fmu(fmi_type="ModelExchange",
solver="CVode")`` with the same tolerance, stop time and output interval.

The FMU is the C VanDerPol of the tests (``tests/support/me_models.py``, FMI 2.0 or 3.0),
compiled here. Both sides record the outputs at every communication point (the master
with its in-memory recorder, fmpy with its recorder). Goal: master time <= 1.3x fmpy's.

    .venv/bin/python bench/model_exchange.py [--fmi-version 2] [--stop-time 100]
                                             [--step 0.01] [--rtol 1e-5] [--repeat 5]

Timings on a shared machine are noisy: the median and the best of ``--repeat`` runs of
each, interleaved, are printed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "support"))

import fmpy  # noqa: E402
import numpy as np  # noqa: E402
from cfmu import build_fmu  # noqa: E402
from me_models import van_der_pol  # noqa: E402

from walkassist.cosim import run_system  # noqa: E402
from walkassist.cosim.fmi.description import Implementation  # noqa: E402
from walkassist.cosim.fmi.solvers import SolverSpec  # noqa: E402
from walkassist.cosim.ssp.system import Component, System  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmi-version", type=int, choices=(2, 3), default=2)
    ap.add_argument("--stop-time", type=float, default=100.0)
    ap.add_argument("--step", type=float, default=0.01)
    ap.add_argument("--rtol", type=float, default=1e-5)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build_fmu(van_der_pol(args.fmi_version), Path(tmp))
        system = System("vdp", str(fmu), (Component(
            "vdp", str(fmu), implementation=Implementation.MODEL_EXCHANGE,
            solver=SolverSpec(rtol=args.rtol)),), stop_time=args.stop_time,
            step_size=args.step)

        def master():
            res = run_system(system, record=True)
            return res.recording.signal("vdp.x0")

        def reference():
            res = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode",
                                    relative_tolerance=args.rtol, stop_time=args.stop_time,
                                    output_interval=args.step)
            return res["x0"]

        times = {"master": [], "fmpy": []}
        results = {}
        for _ in range(args.repeat):
            for name, run in (("master", master), ("fmpy", reference)):
                t0 = time.perf_counter()
                results[name] = run()
                times[name].append(time.perf_counter() - t0)
        n = min(len(results["master"]), len(results["fmpy"]))
        diff = float(np.max(np.abs(results["master"][:n] - results["fmpy"][:n])))
        print(f"VanDerPol FMI {args.fmi_version}.0 ME, CVODE rtol={args.rtol:g}, "
              f"{args.stop_time:g} s at {args.step:g} s ({n} points), "
              f"{args.repeat} runs each, interleaved")
        for name in ("master", "fmpy"):
            ts = times[name]
            print(f"  {name:6s}  median {statistics.median(ts) * 1e3:8.1f} ms   "
                  f"best {min(ts) * 1e3:8.1f} ms")
        ratio = statistics.median(times["master"]) / statistics.median(times["fmpy"])
        best = min(times["master"]) / min(times["fmpy"])
        print(f"  master / fmpy: median {ratio:.3f}, best {best:.3f} (goal <= 1.3)")
        print(f"  largest difference of x0 at the common points: {diff:.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
