"""Time the offline analysis of a realistic run.

The paper's hill case (f_m = 16 N) is run in-process (controller + walker model, no FMI,
:func:`walkassist.models.controller.closed_loop.run_closed_loop`), written through the
project's MCAP logger as the master would, then loaded, measured, checked and reported.
Prints one line per stage with its wall time [s]. Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/analysis.py [OUT_DIR]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

from walkassist.analysis import stability
from walkassist.analysis.metrics import compute_metrics
from walkassist.recording.reader import load_run
from walkassist.analysis.report import analyze
from walkassist.app.visualisation import walk_assist_logger
from walkassist.cosim.observer import ComponentInfo, VariableInfo
from walkassist.models.controller.closed_loop import PAPER_CASES, run_closed_loop
from walkassist.models.walker.dynamics import WalkerParameters, wheel_outputs

_WALKER_OUT = ("x", "y", "z", "theta", "v", "omega", "alpha", "tau_r", "tau_l", "F_g",
               "P_brake", "E_dissipated", "E_injected")


class _View:
    def __init__(self, result, case, fmu_dir: Path):
        self.r = result
        self.slope = case.slope()
        self.p = WalkerParameters()
        self.f_m = case.f_m
        spec = {
            "walker": [("F", "input", "N"), ("K_r", "input", "N.m.s/rad"),
                       ("K_l", "input", "N.m.s/rad")] + [(n, "output", "") for n in _WALKER_OUT],
            "human": [("F", "output", "N")],
            "controller": [("K_r", "output", ""), ("K_l", "output", ""),
                           ("mode", "output", "1"), ("done", "output", "1")],
        }
        self.components = {}
        for name, variables in spec.items():
            path = fmu_dir / f"{name}.fmu"
            path.write_bytes(name.encode())
            self.components[name] = ComponentInfo(
                name, str(path), name, "2.0",
                variables=tuple(VariableInfo(n, "Integer" if n == "mode" else
                                             "Boolean" if n == "done" else "Real", c,
                                             unit=u or None) for n, c, u in variables))
        from walkassist.models.slope import LogisticSlope

        hill = isinstance(self.slope, LogisticSlope)
        self.parameters = {"walker.slope_type": 1 if hill else 0,
                           "walker.slope_h": self.slope.h if hill else 0.2,
                           "walker.slope_k": 2.0, "walker.slope_y0": 3.0,
                           "walker.tau_max": self.p.tau_max, "controller.goal_x": 6.0,
                           "controller.goal_y": 6.0, "controller.goal_theta": math.pi / 2,
                           "controller.goal_v": 1.0, "human.f_m": case.f_m}
        self.system_path = str(fmu_dir)
        self.scenario = f"bench-{case.name}"
        self.step_size_ns = 10_000_000
        self.start_time_ns = 0
        self.stop_time_ns = None
        self.k = 0

    def values(self, component):
        r, k = self.r, self.k
        t = r.time[k]
        F = self.f_m * (1.0 + 0.2 * math.sin(math.pi * t / 2.0))
        s = r.state[k]
        if component == "human":
            return [F]
        if component == "controller":
            return [r.K_r[k], r.K_l[k], int(r.mode[k]), bool(r.done and k == r.time.size - 1)]
        wo = wheel_outputs(tuple(s), r.K_r[k], r.K_l[k], self.p, self.slope)
        return [F, r.K_r[k], r.K_l[k], s[0], s[1], wo.z, s[2], s[3], s[4], wo.alpha,
                wo.tau_r, wo.tau_l, wo.F_g, wo.power_r + wo.power_l, s[5], s[6]]


def main(out_dir: str | None = None) -> None:
    case = [c for c in PAPER_CASES if c.name == "hill-16"][0]
    tmp = Path(out_dir or tempfile.mkdtemp(prefix="bench-analysis-"))
    tmp.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    result = run_closed_loop(case)
    print(f"closed loop (model, not timed for analysis): {time.perf_counter() - t0:.2f} s, "
          f"{result.time.size} samples")
    view = _View(result, case, tmp)
    path = tmp / "hill-16.mcap"
    with walk_assist_logger(path) as obs:
        obs.simulation_initialized(view, 0)
        for k in range(1, result.time.size):
            view.k = k
            obs.step_complete(view, view.step_size_ns, k * view.step_size_ns)
        obs.simulation_ended(view, view.k * view.step_size_ns, None)
    stages = []
    t0 = time.perf_counter()
    run = load_run(path)
    stages.append(("load_run", time.perf_counter() - t0))
    t0 = time.perf_counter()
    compute_metrics(run)
    stages.append(("compute_metrics", time.perf_counter() - t0))
    t0 = time.perf_counter()
    stability.plant_stability(run)
    stages.append(("plant_stability (every sample)", time.perf_counter() - t0))
    t0 = time.perf_counter()
    stability.coupling_stability(run)
    stages.append(("coupling_stability (5 points)", time.perf_counter() - t0))
    t0 = time.perf_counter()
    report = analyze(run, tmp / "report")
    stages.append(("analyze (all + figures)", time.perf_counter() - t0))
    print(f"run: {path} ({path.stat().st_size / 1e3:.0f} kB, {run.time().size} samples)")
    for name, seconds in stages:
        print(f"{name:34s} {seconds:7.3f} s")
    print(f"report: {report.report}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", nargs="?", default=None,
                        help="folder for the run and its report (default: a temporary one)")
    main(parser.parse_args().out_dir)
