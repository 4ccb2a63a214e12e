"""cosim/scenario.py: the scenario file format, short forms, the checks against a system
(every problem of a file at once), TOML and SSP round trips."""

from __future__ import annotations

import dataclasses
import json
import textwrap
import tomllib
from pathlib import Path

import pytest

from cosim_fixtures import coupled_linear_system, fmu_dir, linear_fmus  # noqa: F401 (fixtures)
from walkassist import cli
from walkassist.cosim import run_system
from walkassist.cosim.scenario import (EventAction, Scenario, StageKind, parse_scenario,
                                       parse_short_event, parse_short_manipulator,
                                       read_scenario, system_scenario)
from walkassist.cosim.ssp.reader import read_system
from walkassist.cosim.ssp.system import VariableId
from walkassist.cosim.ssp.writer import write_ssd, write_ssp
from walkassist.errors import ConfigurationError

GOOD = """
[[manipulator]]
name = "sensor"
target = "B.y -> A.u"
type = "delay"
delay = 0.05
initial = 0.0

[[manipulator]]
name = "sensor"
target = "A.u"
type = "noise"
distribution = "uniform"
half_width = 0.1
seed = 2
start = 0.2
stop = 0.6

[[manipulator]]
target = "A.y"
type = "saturate"
max = 0.5

[[event]]
time = 0.3
set = "A.b"
value = 3.0

[[event]]
time_ns = 400000000
retune = "sensor"
half_width = 0.2
delay = 0.1

[[event]]
time = 0.5
stop = "sensor"
"""

BAD = """
[[manipulator]]
target = "A.nope"
type = "delay"
delay = 0.05

[[manipulator]]
target = "B.y"
type = "delay"
delay = -0.1

[[manipulator]]
target = "A.u"
type = "noise"
distribution = "cauchy"
std = 1.0

[[manipulator]]
target = "A.u"
type = "override"
value = 1.0

[[manipulator]]
target = "B.y -> A.u"
type = "override"
value = 2.0

[[manipulator]]
target = "A.u"
type = "delay"
delay = 0.015

[[event]]
time = 2.5
set = "A.b"
value = 1.0

[[event]]
time = 0.105
set = "A.b"
value = 1.0

[[event]]
time = 0.2
set = "A.u"
value = 1.0

[[event]]
time = 0.2
stop = "nobody"
"""


def test_a_scenario_file_reads_and_round_trips_through_toml(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    sc = read_scenario(path, strict=True)
    assert [m.kind for m in sc.manipulators] == [StageKind.DELAY, StageKind.NOISE,
                                                 StageKind.SATURATE]
    assert sc.manipulators[2].name == "saturate:A.y"
    assert sc.manipulators[1].start_ns == 200_000_000 and sc.manipulators[1].stop_ns == 600_000_000
    assert [e.action for e in sc.events] == [EventAction.SET, EventAction.RETUNE, EventAction.STOP]
    assert sc.events[0].time_ns == 300_000_000
    again = (tmp_path / "again.toml")
    again.write_text(sc.to_toml())
    back = read_scenario(again, strict=True)

    def plain(s):
        return ([dataclasses.replace(m, where="") for m in s.manipulators],
                [dataclasses.replace(e, where="") for e in s.events])
    assert plain(back) == plain(sc)


def test_every_problem_of_a_file_at_once(tmp_path, linear_fmus):
    path = tmp_path / "bad.toml"
    path.write_text(BAD)
    system = coupled_linear_system(*linear_fmus, stop_time=1.0, step_size=0.01)
    with pytest.raises(ConfigurationError) as info:
        run_system(system, events=path)
    err = info.value
    assert err.path == str(path) and err.exit_status == 2
    text = "\n".join(err.problems)
    expected = [
        "manipulator[0].target: unknown variable A.nope",
        "manipulator[1].delay: negative delay -0.1 (B.y)",
        "manipulator[2].distribution: unknown distribution 'cauchy' (A.u)",
        "two overrides on one input A.u",
        "manipulator[5].delay: 0.015 s is not a multiple of the step 0.01 s of A (A.u)",
        "event[0].time: time 2.5 s is not before the stop time 1 s",
        "event[1].time: time 0.105 s is between steps",
        "event[2].set: A.u is connected from B.y",
        "event[3].stop: no manipulator named 'nobody'",
        "event[0].set: A.b is a fixed parameter",
        "event[1].set: A.b is a fixed parameter",
    ]
    for e in expected:
        assert e in text, e
    assert all(str(path) in p for p in err.problems)
    assert len(err.problems) == len(expected)


def test_the_cli_reports_a_bad_file_in_one_go_with_exit_2(tmp_path, linear_fmus, capsys):
    ssd = tmp_path / "SystemStructure.ssd"
    write_ssd(coupled_linear_system(*linear_fmus), ssd, inline_parameters=True)
    path = tmp_path / "bad.toml"
    path.write_text(BAD)
    status = cli.main(["run", str(ssd), "--no-log", "--events", str(path),
                       "--delay", "A.u=-1", "--noise", "A.u=poisson:3"])
    err = capsys.readouterr().err
    assert status == 2
    assert "unknown variable A.nope" in err and "--delay A.u=-1" in err
    assert "unknown distribution 'poisson'" in err and "negative delay -1" in err


def test_short_forms():
    sc = parse_short_manipulator("delay", "controller.F=0.08")
    (m,) = sc.manipulators
    assert m.target == VariableId("controller", "F") and m.setting("delay") == 0.08
    (m,) = parse_short_manipulator("noise", "controller.F=gaussian:1.5:seed=3").manipulators
    assert (m.setting("distribution"), m.setting("std"), m.setting("seed")) == ("gaussian", 1.5, 3)
    (m,) = parse_short_manipulator("noise", "x.F=uniform:2:start=1").manipulators
    assert m.setting("half_width") == 2 and m.start_ns == 1_000_000_000
    (m,) = parse_short_manipulator("saturate", "x.F=-5:20").manipulators
    assert (m.setting("min"), m.setting("max")) == (-5, 20)
    (e,) = parse_short_event("3.0:human.f_m=0").events
    assert (e.time_ns, e.action, e.target, e.value) == (3_000_000_000, EventAction.SET,
                                                        "human.f_m", 0)
    assert parse_short_event("soon:human.f_m=0").problems
    assert parse_short_manipulator("delay", "nonsense").problems


def test_study_settings_change_a_named_manipulator():
    sc = parse_scenario({"manipulator": [{"name": "s", "target": "a.u", "type": "delay",
                                          "delay": 0.0}]})
    assert sc.with_settings({"s.delay": 0.2}).manipulators[0].setting("delay") == 0.2
    with pytest.raises(ConfigurationError, match="no manipulator 'x'"):
        sc.with_settings({"x.delay": 0.2})
    with pytest.raises(ConfigurationError, match="negative delay"):
        sc.with_settings({"s.delay": -0.2})


def test_the_scenario_travels_in_an_ssp_annotation(tmp_path, linear_fmus):
    system = coupled_linear_system(*linear_fmus, stop_time=0.5, step_size=0.01)
    sc = parse_scenario({"manipulator": [{"target": "A.y", "type": "bias", "offset": 1.0}],
                         "event": [{"time": 0.0, "set": "A.b", "value": 2.5}]})
    out = write_ssp(dataclasses.replace(system, scenario_text=sc.to_toml()), tmp_path / "s.ssp")
    back = read_system(out)
    again = system_scenario(back)
    assert again.problems == () and [m.kind for m in again.manipulators] == [StageKind.BIAS]
    assert again.events[0].value == 2.5
    # run_system applies it: B sees A.y + 1
    r = run_system(back, record=True)
    assert (r.recording.signal("B.u")[1:] == r.recording.signal("A.y")[1:] + 1.0).all()
    plain = run_system(system, record=True)
    assert not (plain.recording.signal("B.u")[1:] == plain.recording.signal("A.y")[1:] + 1.0).all()


def test_an_empty_scenario_is_false():
    assert not Scenario()
    assert parse_scenario({"manipulator": [{"type": "warp"}]}).problems
    text = textwrap.dedent("""
        [[manipulator]]
        target = "a.u"
        type = "delay"
        delay = 0.1
        colour = "red"
    """)
    assert "unknown key for a delay manipulator" in parse_scenario(tomllib.loads(text)).problems[0]


def test_the_json_schema_accepts_the_shipped_files_and_what_we_write():
    jsonschema = pytest.importorskip("jsonschema")
    root = Path(__file__).resolve().parents[2]
    schema = json.loads((root / "docs" / "scenario.schema.json").read_text())
    validator = jsonschema.Draft202012Validator(schema)
    files = sorted((root / "app" / "systems").glob("*/scenarios/*.toml"))
    assert files
    for f in files:
        assert list(validator.iter_errors(tomllib.loads(f.read_text()))) == [], f
    written = tomllib.loads(parse_scenario(tomllib.loads(GOOD)).to_toml())
    assert list(validator.iter_errors(written)) == []
    bad = {"manipulator": [{"target": "a.u", "type": "delay", "delay": -1.0}],
           "event": [{"time": 1.0, "set": "a.b"}]}
    assert len(list(validator.iter_errors(bad))) == 2


#: Settings at their edges: (table, accepted by the reader, what the JSON Schema says or
#: None where it cannot say it: an order between two settings).
EDGES = [
    ({"type": "delay", "delay": 0.0}, True, True),
    ({"type": "delay", "delay": -0.01}, False, False),
    ({"type": "delay", "delay": 0.02, "initial": 0}, True, True),
    ({"type": "noise", "distribution": "gaussian", "std": 0.0}, True, True),
    ({"type": "noise", "distribution": "gaussian"}, True, True),  # std defaults to 0
    ({"type": "noise", "distribution": "gaussian", "std": -1.0}, False, False),
    ({"type": "noise", "distribution": "uniform", "half_width": -0.5}, False, False),
    ({"type": "noise", "distribution": "uniform", "seed": -1}, False, False),
    ({"type": "noise", "distribution": "uniform", "seed": 1.5}, False, False),
    ({"type": "noise", "distribution": "poisson", "std": 1.0}, False, False),
    ({"type": "quantize", "step": 0.0}, False, False),
    ({"type": "quantize", "step": -0.5}, False, False),
    ({"type": "quantize", "step": 1e-9}, True, True),
    ({"type": "saturate", "min": 0.0}, True, True),
    ({"type": "saturate", "max": 0.0}, True, True),
    ({"type": "saturate", "min": 2.0, "max": 2.0}, True, True),
    ({"type": "saturate", "min": 2.0, "max": 1.0}, False, None),
    ({"type": "saturate"}, False, False),
    ({"type": "bias", "offset": 0}, True, True),
    ({"type": "bias"}, False, False),
    ({"type": "gain", "factor": 0.0}, True, True),
    ({"type": "gain", "factor": -1.0}, True, True),
    ({"type": "rate-limit", "rate": 0.0}, False, False),
    ({"type": "rate-limit", "rate": -1.0}, False, False),
    ({"type": "dropout", "probability": 0.0}, True, True),
    ({"type": "dropout", "probability": 1.0}, True, True),
    ({"type": "dropout", "probability": 1.5}, False, False),
    ({"type": "dropout", "probability": -0.1}, False, False),
    ({"type": "dropout", "period": 0.0}, False, False),
    ({"type": "dropout", "period": 0.1, "duration": 0.0, "value": 0.0}, True, True),
    ({"type": "dropout", "period": 0.1, "duration": -0.01}, False, False),
    ({"type": "dropout", "period": 0.1, "probability": 0.5}, False, False),
    ({"type": "dropout"}, False, False),
    ({"type": "stuck"}, True, True),
    ({"type": "stuck", "value": 0.0}, True, True),
    ({"type": "override", "value": 0.0}, True, True),
    ({"type": "override"}, False, False),
    ({"type": "bias", "offset": 1.0, "start": 0.0, "stop": 0.5}, True, True),
    ({"type": "bias", "offset": 1.0, "start": -0.1}, False, False),
    ({"type": "bias", "offset": 1.0, "start": 0.5, "stop": 0.5}, False, None),
    ({"type": "bias", "offset": 1.0, "enabled": False}, True, True),
    ({"type": "bias", "offset": 1.0, "enabled": 0}, False, False),
]
EVENT_EDGES = [
    ({"time": 0.0, "set": "A.b", "value": 0}, True, True),
    ({"time_ns": 0, "set": "A.b", "value": 0}, True, True),
    ({"time_ns": -1, "set": "A.b", "value": 0}, False, False),
    ({"time": 0.1, "time_ns": 100_000_000, "set": "A.b", "value": 0}, False, False),
    ({"time": 0.1, "set": "A.b"}, False, False),
    ({"time": 0.1, "ramp": "A.b", "to": 1.0, "duration": 0.0}, False, False),
    ({"time": 0.1, "ramp": "A.b", "to": 1.0, "duration": 0.1, "from": 0.0}, True, True),
    ({"time": 0.1, "ramp": "A.b", "duration": 0.1}, False, False),
    ({"time": 0.1, "retune": "s"}, False, False),
    ({"time": 0.1, "retune": "s", "offset": 0.0}, True, True),
    ({"time": 0.1, "start": "s"}, True, True),
]


def _validator():
    """The JSON Schema of docs/scenario.schema.json, as a validator."""
    jsonschema = pytest.importorskip("jsonschema")
    root = Path(__file__).resolve().parents[2]
    return jsonschema.Draft202012Validator(
        json.loads((root / "docs" / "scenario.schema.json").read_text()))


@pytest.mark.parametrize("table, accepted, schema", EDGES,
                         ids=[f"{t['type']}-{i}" for i, (t, _, _) in enumerate(EDGES)])
def test_settings_at_their_edges_read_as_the_schema_says(table, accepted, schema):
    validator = _validator()
    doc = {"manipulator": [{"target": "A.u", **table}]}
    problems = parse_scenario(doc).problems
    assert (problems == ()) is accepted, problems
    if schema is not None:
        assert (list(validator.iter_errors(doc)) == []) is schema


@pytest.mark.parametrize("event, accepted, schema", EVENT_EDGES)
def test_events_at_their_edges_read_as_the_schema_says(event, accepted, schema):
    validator = _validator()
    doc = {"manipulator": [{"name": "s", "target": "A.u", "type": "bias", "offset": 1.0}],
           "event": [event]}
    problems = parse_scenario(doc).problems
    assert (problems == ()) is accepted, problems
    assert (list(validator.iter_errors(doc)) == []) is schema
