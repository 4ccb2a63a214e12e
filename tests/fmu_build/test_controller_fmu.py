"""controller.fmu through fmpy: the same gains as the plain model, bad input, the master."""

from __future__ import annotations

from fmu_support import fmu_paths, fmu_run  # noqa: F401  (fixtures)

import math

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from numpy.testing import assert_allclose

from walkassist.models.controller.mpc import (N_PREVIEW, ControllerMode, ControllerSettings,
                                              Goal, Measurement, MPCController)
from walkassist.models.slope import FlatSlope
from walkassist.models.walker.dynamics import WalkerParameters, integrate

INPUTS = ("x", "y", "theta", "v", "omega", "alpha", "z", "F")


def _measure(state, F):
    return Measurement(state[0], state[1], state[2], state[3], state[4], 0.0, 0.0, F)


def test_model_description_has_no_direct_feedthrough(fmu_paths):
    md = read_model_description(str(fmu_paths["controller"]))
    names = {v.name: v for v in md.modelVariables}
    for name in ("K_r", "K_l", "mode", "done", "plan_tf", "plan_cost", "solve_time",
                 "solve_iterations", "feasibility_margin", "replan_count", "fallback_count",
                 "overrun_count"):
        assert names[name].causality == "output"
    for i in range(N_PREVIEW):
        for kind in ("x", "y", "theta"):
            assert names[f"plan_{kind}_{i}"].causality == "output"
    assert names["mode"].type == "Integer" and names["done"].type == "Boolean"
    outputs = {u.variable.name: u for u in md.outputs}
    assert all(not u.dependencies for u in outputs.values())
    assert names["K_r"].unit == "N.m.s/rad"
    assert names["tau_max"].start == "5.0" or float(names["tau_max"].start) == 5.0


def test_fmu_gives_the_model_gains(fmu_paths, fmu_run):
    """Closed loop with the walker model: FMU and MPCController agree step by step."""
    h, F = 0.01, 10.0
    run = fmu_run(fmu_paths["controller"]).init()
    model = MPCController(ControllerSettings(goal=Goal()))
    params, slope = WalkerParameters(), FlatSlope()
    state = (0.0, 0.0, math.pi / 2, 1.0, 0.0, 0.0, 0.0)
    K_r = K_l = 0.0
    previews = set()
    for k in range(150):
        t = k * h
        meas = _measure(state, F)
        run.set(**{n: getattr(meas, n) for n in INPUTS})
        run.step(h)
        ref = model.step(t, meas, output_time=t + 0.5 * h, stop_time=t + h)
        got = run.get("K_r", "K_l", "mode", "replan_count", "plan_tf", "feasibility_margin")
        assert got[0] == pytest.approx(ref.K_r, abs=1e-12)
        assert got[1] == pytest.approx(ref.K_l, abs=1e-12)
        assert got[2] == int(ref.mode) and got[3] == ref.replan_count
        assert got[4] == pytest.approx(ref.plan_tf, abs=1e-12)
        assert got[5] == pytest.approx(ref.feasibility_margin, abs=1e-12)
        # the preview: the whole plan from its start, changing only at re-plans
        preview = run.get(*(f"plan_y_{i}" for i in range(N_PREVIEW)))
        assert_allclose(preview, ref.preview_y, rtol=0.0, atol=1e-12)
        previews.add(tuple(preview))
        state = integrate(state, h, F, K_r, K_l, params, slope)
        K_r, K_l = got[0], got[1]
    assert run.get("replan_count") == 15
    assert len(previews) == 15  # one preview per plan
    assert run.get("mode") == int(ControllerMode.PASSIVE)
    assert run.get("plan_y_9") == pytest.approx(6.0, abs=1e-9)


@pytest.mark.parametrize("name, value", [("period", 0.0), ("period", -0.1), ("goal_v", 0.0)])
def test_bad_parameter_is_refused_naming_it(fmu_paths, fmu_run, name, value):
    run = fmu_run(fmu_paths["controller"])
    with pytest.raises(FMICallException):
        run.init(**{name: value})
    assert any(name in msg for status, msg in run.log if status >= 3), run.log


def test_bad_grid_fails_initialisation_naming_it(fmu_paths, fmu_run):
    run = fmu_run(fmu_paths["controller"])
    with pytest.raises(FMICallException):
        run.init(n_grid=2, objective=7)
    text = "\n".join(msg for status, msg in run.log if status >= 3)
    assert "n_grid" in text and "objective" in text, run.log


def test_nan_measurement_gives_fallback_not_error(fmu_paths, fmu_run):
    run = fmu_run(fmu_paths["controller"]).init()
    run.set(x=0.0, y=0.0, theta=math.pi / 2, v=1.0, omega=0.0, F=10.0)
    run.step(0.01)
    assert run.get("mode") == int(ControllerMode.PASSIVE)
    run.set(v=math.nan)
    run.step(0.01)
    K_r, K_l, mode, count = run.get("K_r", "K_l", "mode", "fallback_count")
    assert mode == int(ControllerMode.FALLBACK) and count == 1
    assert math.isfinite(K_r) and math.isfinite(K_l) and K_r >= 0.01 and K_l >= 0.01  # braking
    assert any("fallback: non-finite measurement v" in msg for _, msg in run.log), run.log


def test_unreachable_goal_gives_fallback_with_reason(fmu_paths, fmu_run):
    # without a budget every mode is tried to its end
    run = fmu_run(fmu_paths["controller"]).init(goal_x=0.0, goal_y=-3.0, evaluation_budget=0)
    run.set(x=0.0, y=0.0, theta=math.pi / 2, v=1.0, omega=0.0, F=10.0)
    run.step(0.01)
    assert run.get("mode") == int(ControllerMode.FALLBACK)
    assert any("no feasible plan in any mode" in msg for _, msg in run.log), run.log
    assert run.get("overrun_count") == 0
    assert math.isfinite(run.get("K_r")) and math.isfinite(run.get("K_l"))


@pytest.mark.parametrize("scenario", ["paper-flat-10", "paper-slope-16"])
def test_paper_case_through_the_master(fmu_paths, scenario):
    """End to end: walker, human and controller FMUs in the real master, stop on done."""
    from pathlib import Path

    from walkassist.app import run_scenario

    res = run_scenario(scenario, fmu_dir=Path(fmu_paths["controller"]).parent)
    print(f"{scenario} through the master: {res.end_time:.2f} s, "
          f"error {res.goal_error_position * 100:.2f} cm "
          f"{math.degrees(res.goal_error_heading):.2f} deg, modes {dict(res.mode_time)}")
    assert res.stop_reason == "stop_signal"
    assert res.goal_error_position < 0.05
    assert abs(res.goal_error_heading) < math.radians(2.0)
    assert res.mode_time["fallback"] == 0.0
    assert 8.0 < res.end_time < 12.0


def test_coarse_communication_step_through_the_master(fmu_paths):
    """h = 0.05 s: gains at the middle of the held step, stop at the nearest point."""
    from pathlib import Path

    from walkassist.app import run_scenario

    res = run_scenario("paper-flat-10", fmu_dir=Path(fmu_paths["controller"]).parent,
                       step_size=0.05)
    assert res.stop_reason == "stop_signal"
    assert res.goal_error_position < 0.025  # half a step at 1 m/s
    assert abs(res.goal_error_heading) < math.radians(0.5)


def test_every_mode_infeasible_brakes_in_the_recording(fmu_paths, tmp_path):
    """Issue 17: ``controller.tau_max=0.15`` makes every mode infeasible from t = 0. Through
    ``walkassist run`` the recording shows the fallback braking the walker from 1 m/s to
    the safe speed (never faster, K > 0 throughout) and the event on /log."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from mcap.reader import make_reader

    from walkassist.models.controller.safety import SafetySettings

    out = tmp_path / "infeasible.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "walkassist.cli", "run", "--scenario", "paper-flat-10",
         "--fmu-dir", str(Path(fmu_paths["controller"]).parent), "--param",
         "controller.tau_max=0.15", "--stop-time", "20", "--out", str(out), "--no-progress"],
        capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    rows = {"/walker": [], "/controller": [], "/log": []}
    with open(out, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic in rows:
                rows[channel.topic].append(json.loads(message.data))
    safe = SafetySettings()
    v = [r["v"] for r in rows["/walker"]]
    assert max(v) <= 1.0 + 1e-12 and all(b <= a + 1e-9 for a, b in zip(v, v[1:]))
    assert v[-1] == pytest.approx(safe.v_safe, abs=0.01)
    ctrl = rows["/controller"][1:]
    assert all(r["mode"] == int(ControllerMode.FALLBACK) for r in ctrl)
    assert min(min(r["K_r"], r["K_l"]) for r in ctrl) >= safe.K_floor
    logs = [r["message"] for r in rows["/log"]]
    assert any("fallback: " in m and ("no feasible plan" in m or "out of budget" in m)
               for m in logs), logs


def test_a_300_m_corridor_through_the_master_holds_the_walking_speed(fmu_paths):
    """Goal 300 m ahead with the 16 N user, the three FMUs in the real master: speed
    within 0.1 m/s of 1 m/s after the first metres, goal reached (issue 17: 2.4 m/s)."""
    from pathlib import Path

    import numpy as np

    from walkassist.app import run_scenario

    res = run_scenario("corridor-300", fmu_dir=Path(fmu_paths["controller"]).parent,
                       record=True)  # the library's: paper-flat-16 with goal (6, 300), 340 s
    v = res.recording.signal("walker.v")
    y = res.recording.signal("walker.y")
    print(f"corridor 300 m through the master: {res.end_time:.1f} s, v after 5 m "
          f"{v[y > 5].min():.3f}..{v[y > 5].max():.3f} m/s, "
          f"error {res.goal_error_position * 100:.2f} cm")
    assert res.stop_reason == "stop_signal" and res.reached_goal
    assert np.max(np.abs(v[y > 5.0] - 1.0)) < 0.1
    assert res.mode_time["fallback"] == 0.0


def test_horizon_and_budget_parameters_reach_the_model(fmu_paths, fmu_run):
    """horizon = 0 (and no budget: that cold solve needs more): one plan to a goal 60 m
    ahead, about 60 s long; evaluation_budget = 1: nothing fits, the fallback brakes and
    overrun_count shows it."""
    run = fmu_run(fmu_paths["controller"]).init(goal_y=60.0, horizon=0.0, evaluation_budget=0)
    run.set(x=0.0, y=0.0, theta=math.pi / 2, v=1.0, omega=0.0, F=16.0)
    run.step(0.01)
    assert run.get("plan_tf") > 50.0
    run = fmu_run(fmu_paths["controller"]).init(goal_y=60.0)
    run.set(x=0.0, y=0.0, theta=math.pi / 2, v=1.0, omega=0.0, F=16.0)
    run.step(0.01)
    assert run.get("plan_tf") < 14.0  # one horizon of 12 m
    run = fmu_run(fmu_paths["controller"]).init(evaluation_budget=1)
    run.set(x=0.0, y=0.0, theta=math.pi / 2, v=1.0, omega=0.0, F=10.0)
    run.step(0.01)
    assert run.get("mode") == int(ControllerMode.FALLBACK) and run.get("overrun_count") == 1
    assert min(run.get("K_r", "K_l")) > 0.0


_LOADED_BY_ANOTHER_TOOL = """
import sys
import numpy  # the tool's own numpy first: the FMU comes too late to pin the numerics
sys.path.insert(0, {support!r})
from fmu_support import FmuRun
run = FmuRun({fmu!r})
run.init()
run.step(0.01)
for status, message in run.log:
    if "numerics" in message:
        print(status, message)
run.close()
"""


@pytest.mark.parametrize("numerics", ["portable", "native"])
def test_an_fmu_loaded_after_numpy_warns_naming_the_kernel_in_use(fmu_paths, numerics):
    """What the FMU can do in another tool's process: not re-pin, but say what runs."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = _LOADED_BY_ANOTHER_TOOL.format(support=str(Path(__file__).parents[1] / "support"),
                                            fmu=str(fmu_paths["controller"]))
    keep = {k: v for k, v in os.environ.items()
            if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "GLIBC_TUNABLES")}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, timeout=120,
                         env={**keep, "OPENBLAS_CORETYPE": "Nehalem",
                              "WALKASSIST_NUMERICS": numerics}).stdout.splitlines()
    if numerics == "native":
        assert out == []
        return
    assert len(out) == 1 and out[0].startswith("1 numerics: not the portable profile")  # warning
    assert "runs its Nehalem kernels, not Prescott" in out[0]


def test_an_fmu_in_a_pinned_process_says_nothing_of_the_numerics(fmu_paths, fmu_run):
    run = fmu_run(fmu_paths["controller"]).init()
    run.step(0.01)
    assert not [m for _, m in run.log if "numerics" in m]
