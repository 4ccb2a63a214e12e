"""cosim/api.py: run_system/run_scenario and the RunResult summary, end to end through
small C stand-ins for the walker and the controller."""

from __future__ import annotations

import json
import math

import pytest

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import fmu_dir  # noqa: F401 (fixture)
from walkassist import cli
from walkassist.app import run_scenario, run_walkassist
from walkassist.cosim import run_system
from walkassist.cosim.ssp.system import Component, Connection, ParameterValue, System, VariableId
from walkassist.errors import FMUError

V = VariableId


@pytest.fixture(scope="module")
def toy_system(fmu_dir):
    walker = build_fmu(CModel("toy_walker", (
        CVar("v_start", causality="parameter", start=1.0),
        CVar("F", causality="input", start=0.0), CVar("K_r", causality="input", start=0.0),
        CVar("K_l", causality="input", start=0.0),
        CVar("x", causality="output", start=0.0), CVar("y", causality="output", start=0.0),
        CVar("theta", causality="output", start=math.pi / 2)),
        step="V(y) = V(v_start) * (t + h);", dependencies={"x": [], "y": [], "theta": []}),
        fmu_dir)
    controller = build_fmu(CModel("toy_controller", (
        CVar("goal_x", causality="parameter", start=0.0),
        CVar("goal_y", causality="parameter", start=3.05),
        CVar("goal_theta", causality="parameter", start=math.pi / 2 + 0.01),
        CVar("y", causality="input", start=0.0),
        CVar("K_r", causality="output", start=0.0), CVar("K_l", causality="output", start=0.0),
        CVar("mode", "Integer", "output", start=0), CVar("done", "Boolean", "output", start=False)),
        step="V(done) = V(y) >= V(goal_y); V(mode) = V(done) ? 4 : (V(y) < 2.05 ? 0 : 2);",
        dependencies={"K_r": [], "K_l": [], "mode": [], "done": []}), fmu_dir)
    return System("toy", "toy", (Component("walker", str(walker)),
                                 Component("controller", str(controller))),
                  (Connection(V("walker", "y"), V("controller", "y")),
                   Connection(V("controller", "K_r"), V("walker", "K_r")),
                   Connection(V("controller", "K_l"), V("walker", "K_l"))),
                  (ParameterValue(V("walker", "v_start"), "Real", 1.0),),
                  stop_time=20.0, step_size=0.1, stop_signal=V("controller", "done"))


def test_summary_goal_error_and_mode_time(toy_system):
    r = run_walkassist(toy_system)
    assert r.stop_reason == "stop_signal" and r.n_steps == 31
    assert r.end_time == pytest.approx(3.1)
    assert r.goal_error_position == pytest.approx(0.05, abs=1e-12)
    assert r.goal_error_heading == pytest.approx(-0.01, abs=1e-12)
    assert r.mode_time == pytest.approx({"passive": 2.0, "passive_free_heading": 0.0,
                                         "active": 1.0, "fallback": 0.0, "done": 0.1})
    assert r.reached_goal is False  # 5 cm is the limit, 0.57 degrees is fine
    s = json.loads(json.dumps(r.summary()))
    assert s["goal_error_heading_deg"] == pytest.approx(math.degrees(-0.01))
    assert s["real_time_factor"] == pytest.approx(3.1 / s["wall_time"])


def test_parameters_change_the_outcome(toy_system):
    r = run_walkassist(toy_system, parameters={"controller.goal_y": 3.1, "walker.v_start": 2.0})
    # y = 2 t: done at y = 3.2 >= 3.1 after 16 steps
    assert r.n_steps == 16 and r.goal_error_position == pytest.approx(0.1, abs=1e-12)


def test_scenario_without_fmus_is_one_clear_error(tmp_path, capsys):
    with pytest.raises(FMUError) as info:
        run_scenario("paper-flat-16", fmu_dir=tmp_path)
    text = str(info.value)
    assert "3 FMUs cannot be used" in text
    for name in ("walker.fmu", "human_paper.fmu", "controller.fmu"):
        assert str(tmp_path / name) in text
    status = cli.main(["run", "--scenario", "paper-flat-16", "--fmu-dir", str(tmp_path),
                       "--no-log"])
    assert status == 2 and "Traceback" not in capsys.readouterr().err
