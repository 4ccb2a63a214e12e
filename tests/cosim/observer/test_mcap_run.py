"""The MCAP observer end to end: the real master (run_system) drives it on a system of
small C FMUs (``mcap_cfmus.py``), in process and in a subprocess killed with SIGKILL.

The paper's own FMUs through ``walkassist run`` are in test_mcap_paper.py.
"""

from __future__ import annotations

import json
from collections import Counter

import pytest
from mcap.reader import make_reader

from walkassist import cli
from walkassist.cosim import run_system
from walkassist.app.visualisation import DIGITS_OVERRIDES, walk_assist_logger
from walkassist.cosim.observer.mcap_log import WallClock
from walkassist.recording.format import SIGNIFICANT_DIGITS
from walkassist.errors import SimulationError

import mcap_cfmus
from crash import kill_after
from cfmu import build_fmu
import mcap_npm
from mcap_checks import check_layout_resolves, validate_recording

COMPONENT_TOPICS = ("/walker", "/human", "/controller")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return mcap_cfmus.build(tmp_path_factory.mktemp("mcap-cfmus"))


@pytest.fixture(scope="module")
def recorded(fmus, tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap-run") / "run.mcap"
    result = run_system(mcap_cfmus.system(fmus, stop_time=4.0),
                        observers=(walk_assist_logger(path, wall_clock=WallClock.OMIT),))
    return path, result


def _messages(path):
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def test_counts_are_steps_times_channels(recorded):
    path, result = recorded
    counts = Counter(t for t, _, _ in _messages(path))
    assert result.n_steps == 400
    for topic in COMPONENT_TOPICS:
        assert counts[topic] == result.n_steps + 1
    with open(path, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == sum(counts.values())
    assert stats.chunk_count >= 4  # at least one per simulated second


def test_every_message_validates(recorded):
    mcap_npm.install()
    path, _ = recorded
    counts = validate_recording(path)
    assert {"/tf", "/walker/pose", "/walker/user_force", "/controller/plan", "/scene",
            "/log"} <= set(counts)
    assert counts["/controller/plan"] == 9  # the C controller replans every 0.5 s


def test_values_are_those_of_the_run(recorded):
    path, result = recorded
    last = [json.loads(d) for t, _, d in _messages(path) if t == "/walker"][-1]
    for name in ("x", "y", "v", "theta", "E_dissipated"):  # to 12 significant digits
        assert last[name] == float(f"{result.final[f'walker.{name}']:.12g}")
    assert last["t"] == pytest.approx(result.end_time, abs=1e-12)


def test_mode_changes_are_logged(recorded):
    path, _ = recorded
    logs = [(lt, json.loads(d)) for t, lt, d in _messages(path) if t == "/log"]
    text = [m["message"] for _, m in logs]
    assert "mode passive -> active" in text and "mode active -> fallback" in text
    assert any("fallback_count = 1" in m for m in text)
    times = {m["message"]: lt for lt, m in logs}
    assert times["mode passive -> active"] == 1_000_000_000


def test_layout_resolves_in_a_master_run(recorded):
    path, _ = recorded
    assert check_layout_resolves(path) >= 20


def test_identical_input_gives_identical_message_data(recorded, fmus, tmp_path):
    path, _ = recorded
    again = tmp_path / "again.mcap"
    run_system(mcap_cfmus.system(fmus, stop_time=4.0),
               observers=(walk_assist_logger(again, wall_clock=WallClock.OMIT),))
    assert _messages(again) == _messages(path)


def test_provenance_of_a_master_run(recorded, fmus):
    import hashlib

    path, _ = recorded
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    prov = meta["walkassist.provenance"]
    for name, fmu in fmus.items():
        assert prov[f"fmu.{name}.sha256"] == hashlib.sha256(fmu.read_bytes()).hexdigest()
    assert prov["step_size_ns"] == "10000000"
    params = {k: json.loads(v) for k, v in meta["walkassist.parameters"].items()}
    assert params["human.f_m"] == 12.0 and params["walker.slope_type"] == 1
    assert params["walker.m"] == 25.0  # an FMU default, not set by the system


def test_failed_run_is_closed_with_its_error(fmus, tmp_path):
    from walkassist.cosim.ssp.system import ParameterValue, VariableId

    system = mcap_cfmus.system(fmus, stop_time=2.0)
    system = system.with_parameters([ParameterValue(VariableId("walker", "m"), "Real", 0.0)])
    path = tmp_path / "failed.mcap"
    with pytest.raises(SimulationError):
        run_system(system, observers=(walk_assist_logger(path),))
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        logs = [json.loads(m.data) for _, c, m in reader.iter_messages(topics=["/log"])]
    assert logs[-1]["level"] == 4 and "simulation failed" in logs[-1]["message"]


def test_sigkill_mid_run_then_recover(fmus, recorded, tmp_path):
    """Kill a real run after three flushed seconds; every message up to the last flush
    survives, and ``walkassist recover`` makes a complete file of them."""
    fmu_dir = next(iter(fmus.values())).parent
    broken = tmp_path / "killed.mcap"
    # initialisation, then 1 s, 2 s, 3 s
    last = kill_after("mcap_cfmus.py", 4, str(fmu_dir), str(broken))[-1]
    assert last >= 3_000_000_000
    fixed = tmp_path / "fixed.mcap"
    assert cli.main(["recover", str(broken), str(fixed)]) == 0
    got = _messages(fixed)
    for topic in COMPONENT_TOPICS:
        times = [lt for t, lt, _ in got if t == topic]
        assert times[:last // 10_000_000 + 1] == list(range(0, last + 1, 10_000_000))
    # the same messages as the undisturbed 4 s run, up to the last flushed second
    # (that run stops at 4 s; the killed one had 600 s to go, so skip /log's end lines)
    ref = [m for m in _messages(recorded[0]) if m[1] <= last and m[0] != "/log"]
    assert Counter(m for m in got if m[1] <= last and m[0] != "/log") == Counter(ref)


def test_fmi3_components_are_recorded_like_fmi2_ones(tmp_path):
    """The same system of FMI 3.0 FMUs: the recording has the run's values (read from
    the master's FMI 3 buffers: Float64, Int32, Boolean), and the messages validate."""
    import dataclasses
    import fnmatch

    import jsonschema


    models = (mcap_cfmus.walker_model(), mcap_cfmus.human_model(),
              mcap_cfmus.controller_model())
    fmus3 = {m.name: build_fmu(dataclasses.replace(m, fmi_version=3), tmp_path / "fmi3")
             for m in models}
    path = tmp_path / "fmi3.mcap"
    result = run_system(mcap_cfmus.system(fmus3, stop_time=1.0),
                        observers=(walk_assist_logger(path, wall_clock=WallClock.OMIT),))
    with open(path, "rb") as f:
        messages = [(s, c.topic, json.loads(m.data))
                    for s, c, m in make_reader(f).iter_messages()]
    for topic in COMPONENT_TOPICS:
        rows = [d for _, t, d in messages if t == topic]
        assert len(rows) == result.n_steps + 1 == 101
        schema = next(s for s, t, _ in messages if t == topic)
        validator = jsonschema.Draft202012Validator(json.loads(schema.data))
        for row in rows:
            validator.validate(row)
        component = topic[1:]
        for name, value in rows[-1].items():
            final = result.final.get(f"{component}.{name}")
            if isinstance(final, float):
                digits = next((n for pattern, n in DIGITS_OVERRIDES.items()
                               if fnmatch.fnmatchcase(f"{component}.{name}", pattern)),
                              SIGNIFICANT_DIGITS)
                assert value == float(f"{final:.{digits}g}"), (component, name)
            elif final is not None:
                assert value == final, (component, name)
