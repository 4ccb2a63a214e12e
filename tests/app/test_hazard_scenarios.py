"""The hazard scenarios of the safety case (docs/safety.md): each file loads, and each
run through the real FMUs and the real master applies its hazard where and when the
file says. What the controller then does is the safety tests' business
(tests/analysis/test_safety.py, the controller's own)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fmu_support import fmu_paths  # noqa: F401  (fixture)
from walkassist.app import run_scenario
from walkassist.app.scenarios import SCENARIOS, load_scenario, scenario_events
from walkassist.cosim.observer.mcap_log import McapObserver
from walkassist.recording.reader import load_run

HAZARDS = ["let-go-flat", "let-go-slope", "let-go-downhill", "pull-back", "stop-restart",
           "sensor-dead", "sensor-stuck", "sensor-x3", "weak-brakes-downhill",
           "forced-fallback"]


@pytest.fixture(scope="module")
def fmu_dir(fmu_paths):  # noqa: F811
    return fmu_paths["controller"].parent


def test_every_hazard_is_a_shipped_scenario_with_its_file():
    shipped = [n for n, sc in SCENARIOS.items() if sc.description.startswith("hazard:")]
    assert shipped == HAZARDS
    for name in HAZARDS:
        assert scenario_events(name), name  # the file has manipulators or events


def _run(name, fmu_dir, path, stop_time):
    with McapObserver(path, command_line=["test"]) as obs:
        result = run_scenario(name, fmu_dir=fmu_dir, stop_time=stop_time, observers=[obs])
    assert result.stop_reason == "stop_time", result.summary()
    return load_run(path)


def _after(run, time, component="walker"):
    """Samples of ``component`` whose interval starts at or after ``time`` (inputs are
    logged at the end of their interval)."""
    return run.time(component) > time + 1e-9


@pytest.mark.parametrize("name, base", [("let-go-flat", 3.0), ("let-go-slope", 3.0),
                                        ("let-go-downhill", 3.0), ("forced-fallback", 3.0)])
def test_the_let_go_takes_the_push_away_at_3_s(name, base, fmu_dir, tmp_path):
    run = _run(name, fmu_dir, tmp_path / "r.mcap", 3.5)
    after = _after(run, base)
    for key in ("walker.F", "controller.F"):
        assert (run[key][after] == 0.0).all() and (run[key][~after][1:] > 1.0).all(), key
    assert (run["human.F"][after] > 1.0).all()  # the human's own output is untouched


def test_pull_back_and_stop_restart(fmu_dir, tmp_path):
    run = _run("pull-back", fmu_dir, tmp_path / "pull.mcap", 3.5)
    assert (run["walker.F"][_after(run, 3.0)] == -10.0).all()
    run = _run("stop-restart", fmu_dir, tmp_path / "restart.mcap", 8.5)
    t = run.time("walker")
    off = _after(run, 3.0) & ~_after(run, 8.0)
    assert (run["walker.F"][off] == 0.0).all()
    assert_allclose(run["walker.F"][_after(run, 8.0)], run["human.F"][_after(run, 8.0)])
    assert t[off][0] > 3.0 and t[off][-1] <= 8.0 + 1e-9


def test_the_force_sensor_faults(fmu_dir, tmp_path):
    run = _run("sensor-dead", fmu_dir, tmp_path / "dead.mcap", 3.5)
    after = _after(run, 3.0)
    assert (run["controller.F"][after] == 0.0).all()
    assert (run["walker.F"][after] > 5.0).all()  # the user keeps pushing

    run = _run("sensor-stuck", fmu_dir, tmp_path / "stuck.mcap", 5.5)
    stuck, gone = _after(run, 3.0), _after(run, 5.0)
    assert np.unique(run["controller.F"][stuck]).size == 1
    assert run["controller.F"][stuck][0] > 5.0  # the push read at 3 s ...
    assert (run["walker.F"][gone] == 0.0).all()  # ... while nobody pushes from 5 s

    run = _run("sensor-x3", fmu_dir, tmp_path / "x3.mcap", 0.5)
    assert_allclose(run["controller.F"][1:], 3.0 * run["walker.F"][1:])


def test_weak_brakes_downhill_is_the_closed_loop_user_with_weak_brakes(fmu_dir, tmp_path):
    system = load_scenario("weak-brakes-downhill", fmu_dir=fmu_dir)
    human = next(c for c in system.components if c.name == "human")
    assert human.source.endswith("human_speed.fmu")
    assert "human.f_m" not in {str(p.target) for p in system.parameters}  # dropped
    run = _run("weak-brakes-downhill", fmu_dir, tmp_path / "weak.mcap", 1.0)
    for side in ("r", "l"):
        tau = np.abs(run[f"walker.tau_{side}"])
        assert tau.max() <= 0.15 + 1e-12
    assert run.first("walker.tau_max") == 0.15 and run.first("controller.tau_max") == 0.15
