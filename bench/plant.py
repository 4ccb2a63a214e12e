"""Benchmark of the plant and the FMU build (issue 2).

Prints: the integration error of one 0.1 s communication step against a fine reference
(goal: well below 1e-6 m), the cost of the plain walker step and of the walker FMU's
``doStep`` at 0.01 s through fmpy (goal: well under 0.5 ms), of reading all its outputs,
and the time of a full build.

    .venv/bin/python bench/plant.py [--fmu-dir build/fmus] [--repeat 5]

Timings on a shared machine are noisy: the best of ``--repeat`` runs is reported.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

from walkassist.fmu_build.build import build_all, ensure_built  # noqa: E402
from walkassist.models.slope import LogisticSlope  # noqa: E402
from walkassist.models.walker import dynamics  # noqa: E402
from walkassist.models.walker.dynamics import WalkerParameters  # noqa: E402


def _inputs(t):
    return (12.0 + 4.0 * math.sin(2.0 * t), 0.03 + 0.02 * math.sin(0.7 * t),
            0.01 + 0.02 * math.cos(0.9 * t))


def accuracy() -> float:
    """Max position error [m] over 10 s on the paper's hill: 0.1 s steps vs 1e-5 s sub-steps."""
    p, slope = WalkerParameters(), LogisticSlope()
    a = b = (0.0, 1.0, 1.2, 1.0, 0.1, 0.0, 0.0)
    err = 0.0
    for k in range(100):
        u = _inputs(0.1 * k)
        a = dynamics.integrate(a, 0.1, *u, p, slope)
        b = dynamics.integrate(b, 0.1, *u, p, slope, max_substep=1e-5)
        err = max(err, abs(a[0] - b[0]), abs(a[1] - b[1]))
    return err


def plain_step_us(repeat: int) -> float:
    p, slope = WalkerParameters(), LogisticSlope()
    best = math.inf
    for _ in range(repeat):
        s = (0.0, 1.0, 1.2, 1.0, 0.1, 0.0, 0.0)
        t0 = time.perf_counter()
        for k in range(1000):
            s = dynamics.integrate(s, 0.01, 12.0, 0.03, 0.02, p, slope)
        best = min(best, (time.perf_counter() - t0) / 1000)
    return best * 1e6


def fmu_step_us(path: Path, repeat: int) -> tuple[float, float]:
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="walker")
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setInteger([vr["slope_type"]], [1])
    fmu.exitInitializationMode()
    fmu.setReal([vr["F"], vr["K_r"], vr["K_l"]], [12.0, 0.03, 0.02])
    best_step = best_get = math.inf
    t = 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(1000):
            fmu.doStep(t, 0.01)
            t += 0.01
        best_step = min(best_step, (time.perf_counter() - t0) / 1000)
        t0 = time.perf_counter()
        for _ in range(1000):
            fmu.getReal(outputs)
        best_get = min(best_get, (time.perf_counter() - t0) / 1000)
    fmu.terminate()
    fmu.freeInstance()
    return best_step * 1e6, best_get * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="build/fmus")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    paths = ensure_built(args.fmu_dir)
    print(f"integration error, 0.1 s step vs 1e-5 s reference, 10 s on the hill: "
          f"{accuracy():.2e} m   (goal << 1e-6 m)")
    print(f"plain walker step at 0.01 s (5 RK4 sub-steps): {plain_step_us(args.repeat):.1f} us")
    step, get = fmu_step_us(paths["walker"], args.repeat)
    print(f"walker.fmu doStep at 0.01 s through fmpy:    {step:.1f} us   (goal << 500 us)")
    print(f"walker.fmu getReal of all 15 outputs:        {get:.1f} us")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        built = build_all(tmp)
        print(f"full build of {len(built)} FMUs: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
