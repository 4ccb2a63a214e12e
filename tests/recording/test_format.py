"""recording/format.py: the records and messages round-trip through the writer side
(format + sink + writer) and the reader (``load_run``), and old recordings still read."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from walkassist.cosim.observer import ComponentInfo, VariableInfo
from walkassist.errors import RecordingError
from walkassist.recording import format as fmt
from walkassist.recording.reader import load_run
from walkassist.recording.sink import McapSink

PUMP = ComponentInfo("pump", "pump.fmu", "Pump", "3.0", guid="{p}", generation_tool="C", variables=(
    VariableInfo("rho", "Real", "parameter", "fixed", "kg/m3", "Density [kg/m3]", 998.2),
    VariableInfo("n_stages", "Integer", "parameter", "fixed", None, None, 3),
    VariableInfo("label", "String", "parameter", "fixed", None, "Tag", "P-101"),
    VariableInfo("omega", "Real", "input", "continuous", "rad/s", "Shaft speed", 0.0),
    VariableInfo("q", "Real", "output", "continuous", "m3/s", None, None),
    VariableInfo("on", "Boolean", "output", "discrete", None, "Running", False),
    VariableInfo("stage", "Integer", "output", "discrete", None, None, 1),
    VariableInfo("e", "Real", "local", "continuous", "J", "Energy", 0.0),
))


def _write(path, components, rows, parameters):
    """A recording made with the writer-side functions only."""
    with_sink = McapSink(path)
    ids = {}
    with_sink.add_channel(1, fmt.log_channel())
    for name, comp in components.items():
        ids[name] = len(ids) + 2
        with_sink.add_channel(ids[name], fmt.component_channel(comp))
    with_sink.add_metadata(fmt.PROVENANCE, {"scenario": "round-trip", "step_size_ns": "100"})
    with_sink.add_metadata(fmt.PARAMETERS, fmt.encode_parameters(parameters))
    with_sink.add_metadata(fmt.COMPONENTS, fmt.encode_components(components))
    for k, row in enumerate(rows):
        time_ns = 100 * k
        messages = []
        for name, comp in components.items():
            fields = [comp.variables[i] for i in fmt.logged_variables(comp)]
            body = b",".join(
                fmt.Segment([v.name], lambda v=v: (row[name][v.name],), v.type,
                            fmt.real_format(f"{name}.{v.name}", 12) if v.type == "Real"
                            else None).pairs((row[name][v.name],))
                for v in fields)
            messages.append((ids[name], b'{"t":' + fmt.dumps(time_ns * 1e-9) + b"," + body + b"}"))
        with_sink.add_messages(time_ns, messages)
        if k % 2:
            with_sink.flush()
    with_sink.add_messages(100 * len(rows), [(1, fmt.dumps(fmt.log_message(
        100 * len(rows), 2, "master", "simulation ended")))])
    with_sink.close()
    with_sink.close()  # idempotent
    return path


def _rows(n):
    return [{"pump": {"omega": 10.0 * k + 1 / 3, "q": (math.nan if k == 2 else 1e-3 * k),
                      "on": k % 2 == 1, "stage": k, "e": 2.0 ** -30 * k}}
            for k in range(n)]


def test_components_record_round_trips_every_field(tmp_path):
    path = _write(tmp_path / "rt.mcap", {"pump": PUMP}, _rows(5),
                  {"pump.rho": 1000.0, "pump.label": "P-101", "pump.n_stages": 3})
    run = load_run(path, components=None, required=("pump",))
    declared = run.declared("pump")
    # exactly as declared, also where the channel schema has another value (a logged
    # variable without description or unit: the schema's are its name and "1")
    expected = []
    for v in PUMP.variables:
        full = {"name": v.name, "type": v.type, "causality": v.causality,
                "variability": v.variability, "unit": v.unit, "start": v.start,
                "description": v.description}
        expected.append({k: x for k, x in full.items() if x is not None})
    assert declared == expected
    # lean: of the logged Real output q only its name and the missing description
    # (which the schema would give as the name) are written
    record = json.loads(run.metadata[fmt.COMPONENTS]["pump"])
    assert {"name": "q", "description": None} in record["variables"]
    assert run.parameter("pump.rho") == 1000.0 and run.parameter("pump.label") == "P-101"
    assert run.parameter("pump.n_stages") == 3


def test_step_messages_round_trip(tmp_path):
    rows = _rows(6)
    run = load_run(_write(tmp_path / "rt.mcap", {"pump": PUMP}, rows, {}),
                   components=None, required=())
    assert list(run.components) == ["pump"]
    assert_allclose(run.time("pump"), np.arange(6) * 100e-9, rtol=0, atol=1e-18)
    for name in ("omega", "q", "e"):
        expected = [float(f"{r['pump'][name]:.12g}") for r in rows]
        assert_allclose(run[f"pump.{name}"], expected, rtol=0, atol=0, equal_nan=True)
    assert math.isnan(run["pump.q"][2])  # NaN written as null, read as NaN
    assert list(run["pump.on"]) == [float(r["pump"]["on"]) for r in rows]
    assert list(run["pump.stage"]) == list(range(6))
    assert run.unit("pump.omega") == "rad/s" and run.unit("pump.stage") == "1"
    assert run.components["pump"].meta["on"].type == "boolean"
    assert run.inputs("pump") == ("omega",)
    assert run.ignored_topics == ("/log",)


def test_old_full_components_record_reads_alike():
    schema = fmt.component_schema(PUMP)
    lean = fmt.encode_components({"pump": PUMP})["pump"]
    full = json.dumps({"model_name": "Pump", "variables": [
        {k: x for k, x in {"name": v.name, "type": v.type, "causality": v.causality,
                           "variability": v.variability, "unit": v.unit,
                           "description": v.description, "start": v.start}.items()}
        for v in PUMP.variables]})
    decoded_full = fmt.decode_component(full, schema)
    decoded_lean = fmt.decode_component(lean, schema)
    for old, new in zip(decoded_full, decoded_lean):
        # the old record has no description for a logged variable without one
        assert {k: x for k, x in new.items() if k not in ("description", "unit")} == \
            {k: x for k, x in old.items() if k not in ("description", "unit")}
    assert fmt.decode_component("not json", schema) == []
    assert fmt.decode_component(None, schema) == []


def test_names_and_channels():
    channel = fmt.component_channel(PUMP)
    assert (channel.topic, channel.schema_name) == ("/pump", "walkassist.pump")
    assert dict(channel.metadata) == {"component": "pump", "fmu": "pump.fmu"}
    assert fmt.parse_schema(channel.schema) == fmt.component_schema(PUMP)
    assert fmt.is_component_channel("/pump", "walkassist.pump")
    assert not fmt.is_component_channel("/pump", "foxglove.Log")
    assert json.loads(fmt.log_channel().schema)["title"] == fmt.LOG_SCHEMA_NAME
    assert fmt.log_message(1_500_000_001, 3, "master", "x")["timestamp"] == \
        {"sec": 1, "nsec": 500_000_001}


@pytest.mark.parametrize("key, digits, overrides, expected", [
    ("c.x", 12, None, "%.12g"),
    ("c.x", None, None, None),
    ("c.plan_x_1", 12, {"c.plan_[xy]_*": 6}, "%.6g"),
    ("c.plan_x_1", None, {"c.plan_[xy]_*": 6}, "%.6g"),
    ("c.x", 4, {"c.plan_*": 6}, "%.4g"),
])
def test_real_format(key, digits, overrides, expected):
    assert fmt.real_format(key, digits, overrides) == expected


def test_reader_of_any_system_needs_a_component_channel(tmp_path):
    sink = McapSink(tmp_path / "log-only.mcap")
    sink.add_channel(1, fmt.log_channel())
    sink.add_messages(0, [(1, fmt.dumps(fmt.log_message(0, 2, "master", "hello")))])
    sink.close()
    with pytest.raises(RecordingError, match=r"no messages on component channels "
                                             r"\(topics found: /log\)"):
        load_run(tmp_path / "log-only.mcap", components=None, required=())


def test_bad_zstd_level_and_unwritable_path(tmp_path):
    with pytest.raises(RecordingError, match="zstd level 0"):
        McapSink(tmp_path / "x.mcap", zstd_level=0)
    (tmp_path / "file").write_text("")
    with pytest.raises(RecordingError, match="cannot create"):
        McapSink(tmp_path / "file" / "x.mcap")
