"""app/visualisation.py: the walker's Foxglove topics, an extension of the MCAP logger,
driven by the small ExecutionView of mcap_fake_view.py (the real master and FMUs:
test_foxglove.py, tests/cosim/observer/test_mcap_run.py)."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from walkassist.app.visualisation import (DIGITS_OVERRIDES, TOPICS, VIZ_DIGITS,
                                          WALL_CLOCK_VARIABLES, WalkerVisualisation,
                                          walk_assist_logger)
from walkassist.cosim.observer.mcap_log import McapObserver
from walkassist.cosim.observer import ComponentInfo, EventLevel

from mcap_checks import read_recording
from mcap_fake_view import FakeView, drive, fake_run

STEPS = 500  # 5 s of simulation at 10 ms


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("viz")
    path = tmp / "run.mcap"
    obs = walk_assist_logger(path, command_line=["walkassist", "run", "fake"])
    return path, fake_run(obs, tmp, STEPS), obs


def test_every_topic_of_the_walker_and_the_components(run):
    path, view, obs = run
    summary, meta, msgs = read_recording(path)
    topics = {c.topic: summary.schemas[c.schema_id].name
              for c in summary.channels.values()}
    assert topics == {**TOPICS, "/log": "foxglove.Log",
                      **{f"/{n}": f"walkassist.{n}" for n in view.components}}
    prov = meta["walkassist.provenance"]
    assert json.loads(prov["wall_clock_variables"]) == list(WALL_CLOCK_VARIABLES)
    assert obs.digits_overrides == DIGITS_OVERRIDES


def test_only_the_topics_whose_components_exist(tmp_path):
    view = FakeView(tmp_path / "fmus")
    # a system with a human and a controller but no walker: the push comes from the
    # human; no pose, no scene
    del view.components["walker"]
    path = tmp_path / "nowalker.mcap"
    drive(walk_assist_logger(path), view, 60)
    counts = Counter(t for t, *_ in read_recording(path)[2])
    assert set(counts) == {"/human", "/controller", "/log", "/walker/user_force",
                           "/controller/plan"}
    # and without any of them: nothing of the walker at all
    view.components = {"other": ComponentInfo(
        "other", view.components["human"].fmu_path, "other", "2.0",
        variables=view.components["human"].variables)}
    view._values["other"] = view._values["human"]
    path = tmp_path / "other.mcap"
    drive(walk_assist_logger(path), view, 60)
    assert set(t for t, *_ in read_recording(path)[2]) == {"/other", "/log"}


def test_extension_period_is_its_own(tmp_path):
    view = FakeView(tmp_path / "fmus")
    path = tmp_path / "p.mcap"
    drive(McapObserver(path, extensions=(WalkerVisualisation(viz_period_ns=50_000_000),)),
          view, 100)
    counts = Counter(t for t, *_ in read_recording(path)[2])
    assert counts["/tf"] == counts["/walker/pose"] == 100 // 5 + 1
    with pytest.raises(ValueError):
        WalkerVisualisation(viz_period_ns=0)


def test_preview_rounded_by_default(tmp_path):
    view = FakeView(tmp_path / "fmus")
    drive(walk_assist_logger(tmp_path / "d.mcap"), view, 20)
    rows = [json.loads(d) for t, _, _, d, _ in read_recording(tmp_path / "d.mcap")[2]
            if t == "/controller"]
    assert all(float(f"{r['plan_y_1']:.6g}") == r["plan_y_1"] for r in rows)
    view.set_time(20 * view.step_size_ns)
    x = view.values("controller")[2]  # an input: the default 12 digits
    assert rows[-1]["x"] == float(f"{x:.12g}") and float(f"{x:.6g}") != x


def test_log_has_mode_changes_fallbacks_and_master_events(run):
    path, _, _ = run
    _, _, msgs = read_recording(path)
    logs = [(lt, json.loads(d)) for t, lt, _, d, _ in msgs if t == "/log"]
    text = [(m["name"], m["level"], m["message"]) for _, m in logs]
    assert ("controller", EventLevel.INFO, "mode passive -> active") in text
    assert ("controller", EventLevel.WARNING, "mode active -> fallback") in text
    assert ("controller", EventLevel.INFO, "mode fallback -> passive") in text
    assert any(n == "controller" and "fallback_count = 1" in m for n, _, m in text)
    assert ("master", EventLevel.WARNING, "algebraic loop: 3 iterations") in text
    assert text[-1] == ("master", EventLevel.INFO, "simulation ended")
    switch = next(lt for lt, m in logs if m["message"] == "mode passive -> active")
    assert switch == 2_000_000_000


def test_plan_only_when_it_changes_and_static_scene_once(run):
    path, view, obs = run
    _, _, msgs = read_recording(path)
    counts = Counter(t for t, *_ in msgs)
    assert counts["/scene"] == 1
    assert counts["/controller/plan"] == 11  # t = 0, 0.5, ..., 5.0 s
    n_viz = STEPS * view.step_size_ns // obs.extensions[0].viz_period_ns + 1  # from t = 0 on
    assert counts["/tf"] == counts["/walker/pose"] == counts["/walker/user_force"] == n_viz
    scene = json.loads(next(d for t, _, _, d, _ in msgs if t == "/scene"))
    assert {e["id"] for e in scene["entities"]} == {"walker/body", "goal", "terrain"}


def test_foxglove_messages_are_rounded(tmp_path):
    view = FakeView(tmp_path / "fmus")
    path = tmp_path / "v.mcap"
    drive(walk_assist_logger(path), view, 60)
    tfs = [json.loads(d) for t, _, _, d, _ in read_recording(path)[2] if t == "/tf"]
    values = [v for m in tfs for part in ("translation", "rotation")
              for v in m[part].values()]
    assert len(values) == 7 * len(tfs) > 7
    assert all(float(f"{v:.{VIZ_DIGITS}g}") == v for v in values)
    q = tfs[-1]["rotation"]
    assert abs(sum(v * v for v in q.values()) - 1.0) < 1e-6


