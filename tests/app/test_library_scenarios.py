"""The scenario library beyond the paper (app/scenarios.py), through the real master with
the three real FMUs: each reaches its goal within 5 cm and 2 degrees, never above the
speed limit, and shows the behaviour it is there for. corridor-300 runs in
tests/fmu_build/test_controller_fmu.py; corridor-2000 (2000 s) in process in
tests/models/controller/test_mpc.py and in bench/planner.py."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fmu_support import fmu_paths  # noqa: F401  (fixture)
from walkassist.app import run_scenario
from walkassist.app.scenarios import SCENARIOS
from walkassist.models.controller.mpc import ControllerMode
from walkassist.models.controller.safety import SafetySettings

LIBRARY = [n for n, sc in SCENARIOS.items()  # not the paper's, not those of scenario files
           if not n.startswith("paper-") and sc.events_file is None]
QUICK = [n for n in LIBRARY if n not in ("corridor-300", "corridor-2000")]


@pytest.fixture(scope="module")
def fmu_dir(fmu_paths) -> Path:  # noqa: F811
    return Path(fmu_paths["controller"]).parent


def test_the_library_is_shipped():
    assert set(LIBRARY) == {"corridor-100", "corridor-300", "corridor-2000", "u-turn",
                            "weak-user-hill", "downhill", "sharp-heading", "start-at-rest"}
    assert SCENARIOS["corridor-2000"].stop_time > 2000.0


@pytest.mark.parametrize("name", QUICK)
def test_library_scenario_reaches_its_goal(name, fmu_dir):
    r = run_scenario(name, fmu_dir=fmu_dir, record=True)
    v = r.recording.signal("walker.v")
    mode = r.recording.signal("controller.mode")
    K = np.minimum(r.recording.signal("controller.K_r"), r.recording.signal("controller.K_l"))
    print(f"{name}: {r.end_time:.2f} s, {r.goal_error_position * 100:.2f} cm "
          f"{math.degrees(r.goal_error_heading):.2f} deg, v max {v.max():.3f} m/s, "
          f"modes {dict(r.mode_time)}")
    assert r.stop_reason == "stop_signal" and r.reached_goal, r.summary()
    v_max = 1.05 if name == "downhill" else SafetySettings().v_max  # downhill.ssv's
    assert v.max() <= v_max
    # outside the active mode the brakes never drive
    assert np.all(K[1:][mode[1:] != int(ControllerMode.ACTIVE)] >= 0.0)
    y = r.recording.signal("walker.y")
    if name == "corridor-100":
        assert np.max(np.abs(v[y > 5.0] - 1.0)) < 0.1
    elif name == "weak-user-hill":
        assert r.mode_time["active"] > 5.0 and r.final["walker.E_injected"] > 1.0
    elif name == "sharp-heading":
        assert r.mode_time["active"] > 0.5
    elif name == "downhill":
        assert r.mode_time["active"] == 0.0 and r.final["walker.E_injected"] == 0.0
        assert v.max() > v_max - 0.1  # the limit was reached, and held
    elif name == "u-turn":
        assert y.min() < -2.9 and r.final["walker.theta"] == pytest.approx(-math.pi / 2,
                                                                          abs=0.035)
    elif name == "start-at-rest":
        assert v[0] == 0.0 and mode[1] == int(ControllerMode.FALLBACK)
        assert K[1] > 0.0  # braking, not letting go, while the user starts it
        assert r.mode_time["fallback"] < 2.0
