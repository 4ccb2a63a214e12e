"""The MCAP loader: layout, units, robustness to truncation, bad input."""

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from walkassist.recording.reader import load_run
from walkassist.errors import RecordingError

from recordings import straight_run, write_recording


def test_loads_every_component_with_units(straight_mcap):
    run = load_run(straight_mcap)
    assert set(run.components) == {"walker", "human", "controller"}
    t = run.time("walker")
    assert t.size == 61
    assert_allclose(t, np.arange(61) * 0.1, atol=1e-12)
    assert_allclose(run["walker.y"], t * 1.0, atol=1e-12)
    assert run.unit("walker.v") == "m/s"
    assert run.unit("walker.K_r") == "N m s/rad"
    assert run.components["walker"].meta["v"].causality == "output"
    assert run["controller.done"][-1] == 1.0 and run["controller.done"][0] == 0.0
    assert run["walker.slope_table"].dtype == object
    assert "/log" in run.ignored_topics
    assert not run.truncated
    assert run.scenario == "synthetic-straight"
    assert_allclose(run.step_size, 0.1, atol=1e-12)
    assert run.first("walker.tau_max") == 5.0


def test_zero_order_hold_resampling(straight_mcap):
    run = load_run(straight_mcap)
    held = run.at("controller.replan_count", np.array([0.0, 0.49, 0.5, 0.51, 100.0]))
    assert_allclose(held, [1, 1, 2, 2, 13])
    lin = run.at("walker.y", np.array([0.05]), hold=False)
    assert_allclose(lin, [0.05], atol=1e-12)


def test_messages_out_of_time_order_and_null_values(tmp_path):
    # the walker's messages written last step first; its F unknown (null) at 0.3 s
    rows = straight_run()
    rows["walker"][3]["F"] = None
    rows["walker"].reverse()
    run = load_run(write_recording(tmp_path / "r.mcap", rows, in_time_order=False))
    assert_allclose(run.time("walker"), np.arange(61) * 0.1, atol=1e-12)
    assert_allclose(run["walker.y"], run.time("walker"), atol=1e-12)  # rows kept whole
    F = run["walker.F"]
    assert math.isnan(F[3]) and np.all(np.isfinite(np.delete(F, 3)))


def test_truncated_file_yields_the_messages_before_the_cut(tmp_path):
    full = write_recording(tmp_path / "full.mcap", straight_run(), chunk_size=2048)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    run = load_run(cut)
    assert run.truncated
    n = run.time("walker").size
    assert 0 < n < 61
    # what was read is intact
    assert_allclose(run["walker.y"], run.time("walker"), atol=1e-12)


def test_unfinished_file_without_summary_loads(tmp_path):
    # A writer that never finished: no summary, no footer; the chunks flushed so far
    # are read, the last open chunk is lost.
    path = write_recording(tmp_path / "open.mcap", straight_run(), finish=False,
                           chunk_size=2048)
    run = load_run(path)
    assert run.truncated
    assert 0 < run.time("walker").size < 61


def test_missing_file(tmp_path):
    with pytest.raises(RecordingError, match="no such file") as info:
        load_run(tmp_path / "nope.mcap")
    assert info.value.exit_status == 2


def test_not_mcap(tmp_path):
    path = tmp_path / "run.mcap"
    path.write_text("t,x\n0,0\n")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        load_run(path)


def test_mcap_of_another_tool(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("sensor_msgs/Imu", "jsonschema", b"{}")
        cid = w.register_channel("/imu", "json", sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b'{"ax": 1}')
        w.finish()
    with pytest.raises(RecordingError, match=r"no messages on /walker \(topics found: /imu\)"):
        load_run(path, required=("walker",))
    with pytest.raises(RecordingError, match=r"no messages on component channels "
                                             r"\(topics found: /imu\)"):
        load_run(path)


def test_parameters_from_the_metadata_records(active_mcap):
    run = load_run(active_mcap)
    assert "walker.m" not in run  # not in the step messages
    assert run.first("walker.m") == 25.0  # walkassist.parameters
    assert run.first("walker.tau_max") == 5.0  # start value in walkassist.components
    assert run.first("controller.goal_y") == 5.6
    assert math.isnan(run.first("walker.nothing"))
    assert run.inputs("walker") == ("F",)
    assert_allclose(run.step_size, 0.1, atol=1e-15)  # provenance step_size_ns


def _walker_recording(path, components_record):
    """Two steps of a walker channel (schema: every field an output, with the units of
    conftest.UNITS and the description "walker.<name>") and its components record."""
    rows = [dict(t=0.0, x=0.0, v=1.0, F=10.0), dict(t=0.1, x=0.0, v=1.0, F=10.0)]
    return write_recording(path, {"walker": rows}, metadata={
        "walkassist.components": {"walker": json.dumps(components_record)}})


#: The walker's record as the logger wrote it before it was lean: every field of every
#: variable but the logged variables' descriptions; a missing field is no value.
FULL_WALKER = {
    "fmu_path": "walker.fmu", "model_name": "walker", "fmi_version": "2.0",
    "variables": [
        {"name": "m", "type": "Real", "causality": "parameter", "variability": "fixed",
         "unit": "kg", "description": "Mass [kg]", "start": "25.0"},
        {"name": "slope_type", "type": "Integer", "causality": "parameter",
         "variability": "fixed", "description": "Slope profile", "start": "0"},
        {"name": "F", "type": "Real", "causality": "input", "variability": "continuous",
         "unit": "N", "start": "0.0"},
        {"name": "x", "type": "Real", "causality": "output", "variability": "continuous",
         "unit": "m"}]}


def test_an_old_full_components_record_still_reads(tmp_path):
    run = load_run(_walker_recording(tmp_path / "old.mcap", FULL_WALKER))
    assert run.declared("walker") == FULL_WALKER["variables"]
    assert run.parameter("walker.m") == "25.0" and run.first("walker.m") == 25.0
    assert run.parameter("walker.slope_type") == "0"
    assert run.parameter("walker.x") is None  # no start
    # the synthetic schema calls every field an output: the inputs come from the record
    assert run.inputs("walker") == ("F",)


def test_a_lean_components_record_reads_as_documented(tmp_path):
    """docs/architecture.md: a missing field is the schema's (fields of from_schema, for
    a variable the schema has), else the defaults' by causality, else none; null is none."""
    lean = {"model_name": "walker", "fmi_version": "2.0",
            "defaults": {"type": "Real", "causality": "local", "variability": "continuous",
                         "variability.parameter": "fixed"},
            "from_schema": {"causality": "x-causality", "unit": "x-unit",
                            "description": "description"},
            "variables": [
                {"name": "m", "causality": "parameter", "unit": "kg",
                 "description": "Mass [kg]", "start": "25.0"},
                {"name": "slope_type", "type": "Integer", "causality": "parameter",
                 "description": "Slope profile", "start": "0"},
                {"name": "F", "causality": "input", "description": None, "start": "0.0"},
                {"name": "x"},
                {"name": "v", "unit": None, "variability": "discrete"},
                {"name": "E", "unit": "J"}]}  # not in the schema: a local
    run = load_run(_walker_recording(tmp_path / "lean.mcap", lean))
    real = {"type": "Real", "variability": "continuous"}
    assert run.declared("walker") == [
        FULL_WALKER["variables"][0], FULL_WALKER["variables"][1],
        {"name": "F", **real, "causality": "input", "unit": "N", "start": "0.0"},
        {"name": "x", **real, "causality": "output", "unit": "m",
         "description": "walker.x"},
        {"name": "v", "type": "Real", "variability": "discrete", "causality": "output",
         "description": "walker.v"},
        {"name": "E", **real, "causality": "local", "unit": "J"}]
    assert run.parameter("walker.m") == "25.0" and run.first("walker.m") == 25.0
    assert run.parameter("walker.slope_type") == "0"
    assert run.inputs("walker") == ("F",)


def test_arrays_of_integers_beyond_a_double_read_back_exact(tmp_path):
    # FMI 3.0 Int64/UInt64 arrays: exact as int64/uint64 rows, not rounded through floats
    big, top = 2**63 - 1, 2**64 - 1
    rows = {"counter": [{"t": 0.1 * k, "i64": [big - k, -big], "u64": [top - k, 0],
                         "small": [k, 2 * k], "real": [0.5 * k, None]}
                        for k in range(3)]}
    run = load_run(write_recording(tmp_path / "ints.mcap", rows, foxglove=False),
                   components=None, required=())
    i64, u64 = run["counter.i64"], run["counter.u64"]
    assert i64.dtype == np.int64 and i64.shape == (3, 2)
    assert [list(map(int, r)) for r in i64] == [[big - k, -big] for k in range(3)]
    assert u64.dtype == np.uint64 and int(u64[2, 0]) == top - 2
    assert run["counter.small"].dtype == float and run["counter.small"][2, 1] == 4.0
    assert math.isnan(run["counter.real"][1, 1])


def test_integers_beyond_64_bits_from_another_tool_still_read(tmp_path):
    # orjson refuses them; the reader falls back on the standard library's JSON
    rows = {"counter": [{"t": 0.1 * k, "n": 2**70 + k} for k in range(2)]}
    run = load_run(write_recording(tmp_path / "huge.mcap", rows, foxglove=False),
                   components=None, required=())
    assert list(run["counter.n"]) == [2**70, 2**70 + 1]
