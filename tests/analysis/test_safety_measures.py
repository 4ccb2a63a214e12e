"""analysis/safety.py on real recordings (named test_safety_measures.py: the basename
test_safety is tests/models/controller/'s, and the tests are not packages).

The hazard scenarios run through the real FMUs and the real master, logged by the real
MCAP observer, read back by the project's reader. The references come from the recorded
signals by other routes (the walker's cumulative energy at the let-go, the path between
two samples, the mean deceleration), and hold whatever the controller does about the
hazard.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fmu_support import fmu_paths  # noqa: F401  (fixture)
from recordings import straight_run, write_recording
from walkassist.analysis.metrics import compute_metrics, load_walk_assist_run
from walkassist.analysis.safety import (PUSH_THRESHOLD, REST_SPEED, SAFETY_STATE_NAMES,
                                        let_gos, safety_metrics)
from walkassist.app import run_scenario
from walkassist.cosim.observer.mcap_log import McapObserver
from walkassist.models.controller.supervisor import SafetyState

H = 0.01  # [s]: the paper system's step


@pytest.fixture(scope="module")
def fmu_dir(fmu_paths):  # noqa: F811
    return fmu_paths["controller"].parent


def _record(name, fmu_dir, path, **kwargs):
    with McapObserver(path, command_line=["test"]) as obs:
        run_scenario(name, fmu_dir=fmu_dir, observers=[obs], **kwargs)
    return load_walk_assist_run(path)


def _path_length(run, t0, t1):
    """Polygon length through the walker's positions from the sample at t0 to t1."""
    t = run.time("walker")
    sel = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    x, y, z = (run[f"walker.{c}"][sel] for c in ("x", "y", "z"))
    return float(np.sum(np.sqrt(np.diff(x) ** 2 + np.diff(y) ** 2 + np.diff(z) ** 2)))


def _value_at(run, key, time):
    t = run.time(key.partition(".")[0])
    return float(run[key][np.argmin(np.abs(t - time))])


def _assert_rest_is_the_first_sample_below(run, episode):
    """time_to_rest names the first sample after the let-go with |v| < 0.05 m/s."""
    t, v = run.time("walker"), np.abs(run["walker.v"])
    sel = (t >= episode.time - 1e-9) & (t <= episode.end + 1e-9)
    below = t[sel][v[sel] < REST_SPEED]
    if episode.rests:
        assert below.size
        assert_allclose(episode.time + episode.time_to_rest, below[0], atol=1e-9)
        assert_allclose(episode.distance_to_rest,
                        _path_length(run, episode.time, below[0]), rtol=1e-9, atol=1e-12)
        assert_allclose(episode.speed_after_rest, np.max(v[sel][t[sel] >= below[0] - 1e-9]))
        last = t[sel] >= max(below[0], episode.end - 1.0) - 1e-9  # the last second at rest
        assert_allclose(episode.creep_speed, np.max(v[sel][last]))
        assert episode.creep_speed <= episode.speed_after_rest
    else:
        assert below.size == 0 and math.isinf(episode.distance_to_rest)
        assert math.isnan(episode.creep_speed) and math.isnan(episode.speed_after_rest)


def _assert_states_cover_the_run(run, m):
    """With the controller's safety output every interval is in one named state; without
    it (an older controller) the times are unknown and the run still analyses."""
    times = [m[f"time_in_safety_{n}"] for n in SAFETY_STATE_NAMES.values()]
    if "controller.safety" in run:
        assert m["safety_recorded"]
        codes = set(np.unique(np.round(run["controller.safety"])).astype(int))
        assert codes <= set(SAFETY_STATE_NAMES)
        assert_allclose(sum(times), m["duration"], atol=1e-9)
    else:
        assert not m["safety_recorded"] and all(math.isnan(x) for x in times)


def test_a_run_without_hazard_has_no_let_go_and_injects_nothing_unpushed(fmu_dir, tmp_path):
    run = _record("paper-flat-16", fmu_dir, tmp_path / "flat.mcap", stop_time=2.0)
    m = {**compute_metrics(run), **safety_metrics(run)}
    assert (run["walker.F"][1:] > 5.0).all()  # the user pushes all the time
    assert m["n_let_go"] == 0 and let_gos(run) == []
    assert math.isnan(m["let_go_time_to_rest_max"]) and m["let_go_all_rest"]
    assert m["energy_injected_unpushed"] == 0.0
    assert m["v_max"] == 1.5 and m["speed_over_limit_max"] == 0.0 and m["time_over_limit"] == 0.0
    assert_allclose(m["speed_max"], np.max(np.abs(run["walker.v"])))
    _assert_states_cover_the_run(run, m)


def test_let_go_on_flat_ground_is_found_at_3_s_with_its_unpushed_energy(fmu_dir, tmp_path):
    run = _record("let-go-flat", fmu_dir, tmp_path / "let-go.mcap", stop_time=6.0)
    m = safety_metrics(run)
    (episode,) = let_gos(run)
    assert m["n_let_go"] == 1
    assert_allclose([episode.time, episode.end], [3.0, 6.0], atol=1e-9)
    assert_allclose(episode.speed, abs(_value_at(run, "walker.v", 3.0)))
    # nobody pushes from the step at 3 s to the end: the energy the motors injected
    # then is the walker's cumulative E_injected from 3 s on
    e = run["walker.E_injected"]
    assert_allclose(m["energy_injected_unpushed"], e[-1] - _value_at(run, "walker.E_injected", 3.0),
                    atol=1e-9)
    assert_allclose(episode.distance, _path_length(run, 3.0, 6.0), rtol=1e-9)
    # the speed-up is measured against the speed at the let-go
    t, v = run.time("walker"), np.abs(run["walker.v"])
    assert_allclose(episode.speed_rise, max(np.max(v[t >= 3.0 - 1e-9]) - episode.speed, 0.0))
    _assert_rest_is_the_first_sample_below(run, episode)
    # the largest deceleration is at least the mean one over any stretch
    mean_drop = max((v[k] - v[-1]) / (t[-1] - t[k]) for k in range(0, t.size - 1, 50))
    assert m["deceleration_max"] >= mean_drop - 1e-12
    assert m["deceleration_max"] >= 0.0
    _assert_states_cover_the_run(run, m)


def test_the_fallback_alone_brings_the_walker_to_rest_after_a_let_go(fmu_dir, tmp_path):
    run = _record("forced-fallback", fmu_dir, tmp_path / "fallback.mcap")
    m = safety_metrics(run)
    (episode,) = let_gos(run)
    assert_allclose(episode.time, 3.0, atol=1e-9)
    assert episode.rests and m["let_go_all_rest"]
    assert m["let_go_time_to_rest_max"] == episode.time_to_rest > 0.0
    _assert_rest_is_the_first_sample_below(run, episode)
    assert m["let_go_speed_after_rest_max"] == episode.speed_after_rest < REST_SPEED
    # a part of what the motors injected over the whole run
    assert 0.0 <= m["energy_injected_unpushed"] <= compute_metrics(run)["energy_injected"] + 1e-12


def test_weak_brakes_downhill_exceed_the_limit_and_it_is_measured(fmu_dir, tmp_path):
    """Physics wins: brakes of 0.15 N m per wheel cannot hold 1.05 m/s downhill."""
    run = _record("weak-brakes-downhill", fmu_dir, tmp_path / "weak.mcap", stop_time=3.0)
    m = safety_metrics(run)
    assert m["v_max"] == 1.05  # the downhill parameter set's limit
    t, v = run.time("walker"), np.abs(run["walker.v"])
    assert m["speed_over_limit_max"] > 0.1
    assert_allclose(m["speed_over_limit_max"], np.max(v) - 1.05)
    assert_allclose(m["time_over_limit"], H * np.count_nonzero(v[:-1] > 1.05), atol=1e-9)
    assert 0.0 < m["time_over_limit"] < 3.0


def _states_recording(path, codes, *, grip=None, safety=True):
    """A straight walk (10 N push, 0.1 s samples) whose controller reports ``codes``."""
    rows = straight_run(t_end=0.1 * (len(codes) - 1), dt=0.1)
    for k, code in enumerate(codes):
        if safety:
            rows["controller"][k]["safety"] = int(code)
        if grip is not None:
            rows["human"][k]["grip"] = bool(grip[k])
    return load_walk_assist_run(write_recording(path, rows))


def test_time_in_each_safety_state_from_the_controllers_output(tmp_path):
    codes = [SafetyState.OK] * 3 + [SafetyState.USER_ABSENT] * 4 + [SafetyState.STOPPING] * 2 \
        + [SafetyState.EMERGENCY_STOP]
    m = safety_metrics(_states_recording(tmp_path / "states.mcap", codes))
    assert m["safety_recorded"]
    # the state at t_k holds over [t_k, t_k+1): the last sample has no interval
    expected = {"ok": 0.3, "user_absent": 0.4, "stopping": 0.2, "limit_exceeded": 0.0,
                "brakes_saturated": 0.0, "emergency_stop": 0.0}
    for name, value in expected.items():
        assert_allclose(m[f"time_in_safety_{name}"], value, atol=1e-9)
    older = safety_metrics(_states_recording(tmp_path / "old.mcap", codes, safety=False))
    assert not older["safety_recorded"]
    assert all(math.isnan(older[f"time_in_safety_{n}"]) for n in expected)


def test_an_open_grip_is_a_let_go_even_while_the_force_reads_a_push(tmp_path):
    grip = [True] * 4 + [False] * 3 + [True] * 4
    run = _states_recording(tmp_path / "grip.mcap", [0] * len(grip), grip=grip)
    assert (run["walker.F"][1:] > PUSH_THRESHOLD).all()  # [0]: the start value
    (episode,) = let_gos(run)
    assert_allclose([episode.time, episode.end], [0.4, 0.7], atol=1e-9)
    assert not episode.rests  # it walks on at 1 m/s
    assert_allclose(episode.distance, 0.3, atol=1e-9)
    assert safety_metrics(run)["energy_injected_unpushed"] == 0.0


def test_walkassist_analyze_reports_the_safety_case(fmu_dir, tmp_path):
    from walkassist import cli

    run = _record("let-go-flat", fmu_dir, tmp_path / "let-go.mcap", stop_time=4.0)
    assert cli.main(["analyze", str(tmp_path / "let-go.mcap"), "-o", str(tmp_path / "r")]) == 0
    text = (tmp_path / "r" / "report.md").read_text()
    section = text[text.index("## Safety"):text.index("## Stability")]
    assert "| 3 | 4 |" in section  # the let-go and the end of the run, in its table
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())["metrics"]
    expected = safety_metrics(run)
    for key in ("n_let_go", "energy_injected_unpushed", "deceleration_max", "speed_max"):
        assert_allclose(metrics[key], expected[key])
    assert f"`energy_injected_unpushed` | J | {expected['energy_injected_unpushed']:.4g}" \
        in section
