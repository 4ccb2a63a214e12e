"""cosim/observer/mcap_log.py: the MCAP observer, driven by a small in-test ExecutionView.

The walker's Foxglove topics (an extension the application attaches) are tested in
tests/app/test_visualisation.py.

End-to-end runs with the real master and FMUs are in test_mcap_run.py.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter, defaultdict

import jsonschema
import pytest
from mcap.stream_reader import StreamReader
from mcap.records import Chunk

from walkassist.cosim.observer.mcap_log import LoggerExtension, McapObserver, WallClock
from walkassist.recording.format import Channel
from walkassist.recording.format import component_schema, logged_variables
from walkassist.cosim.observer import EventLevel
from walkassist.errors import RecordingError

from mcap_checks import read_recording
from mcap_fake_view import FakeView, drive, fake_run

STEPS = 500  # 5 s of simulation at 10 ms
WALL_CLOCK_VARIABLES = ("controller.solve_time",)  # the fake controller's clock reading


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mcap")
    path = tmp / "run.mcap"
    obs = McapObserver(path, command_line=["walkassist", "run", "fake"])
    return path, fake_run(obs, tmp, STEPS), obs


def test_one_message_per_component_and_step(run):
    path, view, obs = run
    summary, _, msgs = read_recording(path)
    counts = Counter(topic for topic, *_ in msgs)
    for name in view.components:
        assert counts[f"/{name}"] == STEPS + 1
    assert summary.statistics.message_count == len(msgs) == obs.messages_written
    assert summary.statistics.chunk_count >= 5
    # the logger names no component: only the components' channels and /log
    assert set(counts) == {"/walker", "/human", "/controller", "/log"}


def test_every_variable_is_logged_and_validates(run):
    path, view, _ = run
    _, _, msgs = read_recording(path)
    schemas = {}
    for topic, _, _, data, schema in msgs:
        if schema.name.startswith("walkassist."):
            if schema.id not in schemas:
                schemas[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            schemas[schema.id].validate(json.loads(data))
    assert len(schemas) == 3
    walker = [json.loads(d) for t, _, _, d, _ in msgs if t == "/walker"]
    info = view.components["walker"]
    names = {info.variables[i].name for i in logged_variables(info)}
    assert names == {v.name for v in info.variables if v.causality != "parameter"}
    assert set(walker[0]) == names | {"t"}
    # values are the view's values at that step
    view.set_time(1_230_000_000)
    expected = dict(zip([v.name for v in info.variables], view.values("walker")))
    row = next(m for m in walker if m["t"] == pytest.approx(1.23, abs=1e-12))
    for name in names:  # by default to 12 significant digits
        assert row[name] == pytest.approx(expected[name], rel=5e-12, abs=0.0)
        assert row[name] == float(f"{expected[name]:.12g}")


def test_exact_values_without_rounding(tmp_path):
    view = FakeView(tmp_path / "fmus")
    drive(McapObserver(tmp_path / "exact.mcap", significant_digits=None,
                       digits_overrides={}), view, 20)
    _, _, msgs = read_recording(tmp_path / "exact.mcap")
    last = json.loads(next(d for t, _, _, d, _ in reversed(msgs) if t == "/walker"))
    info = view.components["walker"]
    for v, value in zip(info.variables, view.values("walker")):
        if v.causality != "parameter":
            assert last[v.name] == value  # bit for bit
    digits = max(len(str(x).replace("-", "").replace(".", "").lstrip("0"))
                 for x in last.values() if type(x) is float)
    assert digits > 10


def test_rounded_values_have_at_most_the_digits_asked(tmp_path):
    view = FakeView(tmp_path / "fmus")
    drive(McapObserver(tmp_path / "r.mcap", significant_digits=6), view, 20)
    _, _, msgs = read_recording(tmp_path / "r.mcap")
    for t, _, _, d, _ in msgs:
        if t in ("/walker", "/controller"):
            text = d.decode()
            row = json.loads(text)
            for key, x in row.items():
                if type(x) is float and key != "t":
                    assert float(f"{x:.6g}") == x, (key, x)
            assert "NaN" not in text


def test_schema_has_units_and_causality(run):
    _, view, _ = run
    schema = component_schema(view.components["controller"])
    props = schema["properties"]
    assert props["t"]["x-unit"] == "s"
    assert props["mode"]["type"] == "integer" and props["done"]["type"] == "boolean"
    assert props["x"]["x-unit"] == "m" and props["x"]["x-causality"] == "input"
    assert props["K_r"]["x-causality"] == "output"
    assert "goal_x" not in props  # parameters go to metadata
    jsonschema.Draft202012Validator.check_schema(schema)


def test_times_are_simulation_time_and_monotonic(run):
    path, view, _ = run
    _, _, msgs = read_recording(path)
    times = [lt for _, lt, _, _, _ in msgs]
    assert times == sorted(times)
    for topic, lt, pt, data, _ in msgs:
        assert lt == pt
        if topic in ("/walker", "/human", "/controller"):
            assert lt == round(json.loads(data)["t"] * 1e9)
    assert times[-1] == STEPS * view.step_size_ns


def test_chunks_close_every_simulated_second(run):
    path, _, _ = run
    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records
                  if isinstance(r, Chunk)]
    assert all(c.compression == "zstd" for c in chunks)
    starts = [c.message_start_time for c in chunks]
    assert all(b - a <= 1_000_000_000 for a, b in zip(starts, starts[1:]))
    assert all(c.message_end_time - c.message_start_time <= 1_000_000_000 for c in chunks)


def test_provenance_and_parameters(run):
    path, view, _ = run
    _, meta, _ = read_recording(path)
    prov = meta["walkassist.provenance"]
    for name, comp in view.components.items():
        with open(comp.fmu_path, "rb") as f:
            assert prov[f"fmu.{name}.sha256"] == hashlib.sha256(f.read()).hexdigest()
    with open(view.system_path, "rb") as f:
        assert prov["system.sha256"] == hashlib.sha256(f.read()).hexdigest()
    assert json.loads(prov["command_line"]) == ["walkassist", "run", "fake"]
    # the fake view has no coupling (optional attributes): the keys are left out
    assert not {"algorithm", "coupling_order", "connections", "step_multiples",
                "algebraic_loops"} & set(prov)
    assert prov["version.mcap"] and prov["version.walkassist"] == "0.1.0"
    assert prov["git_commit"]
    params = {k: json.loads(v) for k, v in meta["walkassist.parameters"].items()}
    assert params == view.parameters
    comps = {k: json.loads(v) for k, v in meta["walkassist.components"].items()}
    assert [v["name"] for v in comps["walker"]["variables"]] == \
        [v.name for v in view.components["walker"].variables]
    assert comps["human"]["variables"][0]["start"] == 10.0


def _record(path, wall_clock):
    drive(McapObserver(path, wall_clock=wall_clock, wall_clock_variables=WALL_CLOCK_VARIABLES),
          FakeView(path.parent / "fmus"), 120)
    return [(t, lt, d) for t, lt, _, d, _ in read_recording(path)[2]]


def test_identical_message_data_for_identical_runs(tmp_path):
    first = _record(tmp_path / "a.mcap", WallClock.OMIT)
    second = _record(tmp_path / "b.mcap", WallClock.OMIT)
    assert first == second and len(first) > 360
    assert json.loads(read_recording(tmp_path / "a.mcap")[1]["walkassist.provenance"][
        "wall_clock_variables"]) == list(WALL_CLOCK_VARIABLES)
    rows = [json.loads(d) for t, _, d in first if t == "/controller"]
    assert {r["solve_time"] for r in rows} == {0.0}


def test_only_wall_clock_variables_differ_when_recorded(tmp_path):
    first = _record(tmp_path / "a.mcap", WallClock.RECORD)
    second = _record(tmp_path / "b.mcap", WallClock.RECORD)
    assert first != second  # the fake's solve_time reads the clock
    assert [(t, lt) for t, lt, _ in first] == [(t, lt) for t, lt, _ in second]
    differing = set()
    for (topic, _, a), (_, _, b) in zip(first, second):
        a, b = json.loads(a), json.loads(b)
        differing |= {f"{topic[1:]}.{k}" for k in a if a[k] != b[k]}
    assert differing == set(WALL_CLOCK_VARIABLES)


def test_failed_run_is_closed_with_summary_and_error(tmp_path):
    view = FakeView(tmp_path / "fmus")
    obs = McapObserver(tmp_path / "failed.mcap")
    obs.simulation_initialized(view, 0)
    view.set_time(10_000_000)
    obs.step_complete(view, 10_000_000, 10_000_000)
    obs.simulation_ended(view, 10_000_000, RuntimeError("walker diverged"))
    obs.close()
    obs.close()  # idempotent
    summary, _, msgs = read_recording(tmp_path / "failed.mcap")
    assert summary is not None and summary.statistics.message_count == len(msgs)
    last = json.loads(msgs[-1][3])
    assert msgs[-1][0] == "/log" and last["level"] == EventLevel.ERROR
    assert "walker diverged" in last["message"]


def test_non_finite_values_are_written_as_null(tmp_path):
    view = FakeView(tmp_path / "fmus")
    obs = McapObserver(tmp_path / "nan.mcap")
    obs.simulation_initialized(view, 0)
    view._values["walker"][6] = math.nan  # y
    obs.step_complete(view, 10_000_000, 10_000_000)
    obs.close()
    _, _, msgs = read_recording(tmp_path / "nan.mcap")
    walker = [json.loads(d) for t, _, _, d, _ in msgs if t == "/walker"]
    assert walker[-1]["y"] is None and math.isfinite(walker[-1]["x"])


def test_unwritable_path_is_a_recording_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(RecordingError):
        McapObserver(blocker / "sub" / "run.mcap")


def test_events_before_initialisation_are_kept(tmp_path):
    view = FakeView(tmp_path / "fmus")
    obs = McapObserver(tmp_path / "early.mcap")
    obs.event_logged(0, EventLevel.INFO, "master", "loading")
    obs.simulation_initialized(view, 0)
    obs.close()
    _, _, msgs = read_recording(tmp_path / "early.mcap")
    by_topic = defaultdict(list)
    for t, _, _, d, _ in msgs:
        by_topic[t].append(json.loads(d))
    assert by_topic["/log"][0]["message"] == "loading"
    assert len(by_topic["/walker"]) == 1


def test_plan_preview_has_fewer_digits(tmp_path):
    view = FakeView(tmp_path / "fmus")
    path = tmp_path / "p.mcap"
    drive(McapObserver(path, digits_overrides={"controller.plan_[xyt]*_[0-9]*": 3}), view, 60)
    rows = [json.loads(d) for t, _, _, d, _ in read_recording(path)[2] if t == "/controller"]
    preview = [r[k] for r in rows for k in r if k.startswith("plan_")]
    assert preview and all(float(f"{v:.3g}") == v for v in preview)
    # other Reals stay exact: x has more than 3 digits
    assert any(float(f"{r['x']:.3g}") != r["x"] for r in rows)


@pytest.mark.parametrize("row, expected", [
    ([1.5, 2, True], {"a": 1.5, "n": 2, "b": True}),
    ([math.nan, 3, False], {"a": None, "n": 3, "b": False}),
    ([math.inf, -1, True], {"a": None, "n": -1, "b": True}),
])
def test_step_message_encoding_edge_cases(row, expected):
    import numpy as np

    from walkassist.cosim.observer.mcap_log import _Channel
    from walkassist.cosim.observer import ComponentInfo, VariableInfo

    class View:  # a view without a reader of its own: values() only
        def __init__(self, info):
            self.components = {"c": info}
            self.row = []

        def values(self, component):
            return self.row

    variables = (VariableInfo("a", "Real", "output"), VariableInfo("n", "Integer", "output"),
                 VariableInfo("b", "Boolean", "output"))
    view = View(ComponentInfo("c", "c.fmu", "c", "2.0", variables=variables))
    for digits in (None, 12):
        channel = _Channel(view, view.components["c"], 1, digits=digits)
        view.row = row
        assert json.loads(channel.encode(b'{"t":0.07')) == {"t": 0.07, **expected}
        # numpy scalars (not what fmpy returns, but possible from other masters)
        view.row = [np.float64(row[0]), np.int32(row[1]), np.bool_(row[2])]
        assert json.loads(channel.encode(b'{"t":0.07')) == {"t": 0.07, **expected}


class _ListSink:
    """A message sink that keeps everything it is given, in order."""

    def __init__(self):
        self.channels, self.metadata, self.messages = {}, {}, []
        self.flushes = self.closes = 0

    def add_channel(self, channel_id, channel):
        assert channel_id not in self.channels
        self.channels[channel_id] = channel

    def add_metadata(self, name, record):
        self.metadata[name] = dict(record)

    def add_messages(self, time_ns, messages):
        for channel_id, data in messages:
            assert channel_id in self.channels  # declared before its first message
            self.messages.append((self.channels[channel_id].topic, time_ns, bytes(data)))

    def flush(self):
        self.flushes += 1

    def close(self):
        self.closes += 1


class _Speedometer(LoggerExtension):
    """An extension: the walker's speed on /speed every 10th step, a line when fast."""

    def __init__(self):
        self.calls = []

    def channels(self, view):
        self.calls.append("channels")
        self.on = "walker" in view.components
        if not self.on:
            return ()
        schema = json.dumps({"type": "object", "properties": {"v": {"type": "number"}}})
        return [Channel("/speed", "example.Speed", schema.encode())]

    def initialized(self, view, time_ns, out):
        self.calls.append("initialized")
        if self.on:
            out.publish("/speed", time_ns, b'{"v":0}')

    def sampled(self, view, time_ns, out):
        if self.on and time_ns % 100_000_000 == 0:
            v = view.values("walker")[9]
            out.publish("/speed", time_ns, {"v": v})
            if v > 0.5:
                out.log(time_ns, EventLevel.INFO, "speedometer", "fast")


def test_extension_channels_messages_and_log_lines(tmp_path):
    path = tmp_path / "ext.mcap"
    extension = _Speedometer()
    drive(McapObserver(path, extensions=(extension,)), FakeView(tmp_path / "fmus"), 200)
    assert extension.calls == ["channels", "initialized"]
    summary, _, msgs = read_recording(path)
    speeds = [(lt, json.loads(d)) for t, lt, _, d, _ in msgs if t == "/speed"]
    # the initial message, then one at every 0.1 s from t = 0 (the initial values) on
    assert [lt for lt, _ in speeds] == [0, *range(0, 2_000_000_001, 100_000_000)]
    assert speeds[-1][1]["v"] == pytest.approx(0.8 * (1.0 - math.exp(-2.0)), rel=1e-12)
    fast = [lt for t, lt, _, d, _ in msgs if t == "/log" and b'"fast"' in d]
    assert fast and fast[0] == next(lt for lt, m in speeds[1:] if m["v"] > 0.5)
    schema = next(s for s in summary.schemas.values() if s.name == "example.Speed")
    assert json.loads(schema.data)["properties"] == {"v": {"type": "number"}}


def test_extension_without_its_components_adds_nothing(tmp_path):
    view = FakeView(tmp_path / "fmus")
    del view.components["walker"]
    path = tmp_path / "none.mcap"
    extension = _Speedometer()
    drive(McapObserver(path, extensions=(extension,)), view, 20)
    assert extension.calls == ["channels", "initialized"]
    assert {t for t, *_ in read_recording(path)[2]} == {"/human", "/controller", "/log"}


def test_publishing_to_an_undeclared_topic_is_an_error(tmp_path):
    class Stray(LoggerExtension):
        def initialized(self, view, time_ns, out):
            out.publish("/nowhere", time_ns, {})

    obs = McapObserver(tmp_path / "stray.mcap", extensions=(Stray(),))
    with pytest.raises(RecordingError, match="/nowhere"):
        obs.simulation_initialized(FakeView(tmp_path / "fmus"), 0)
    obs.close()

    class Impostor(LoggerExtension):  # a component's channel is not an extension's
        def sampled(self, view, time_ns, out):
            out.publish("/walker", time_ns, {"t": 0.0})

    obs = McapObserver(tmp_path / "impostor.mcap", extensions=(Impostor(),))
    with pytest.raises(RecordingError, match="/walker"):
        obs.simulation_initialized(FakeView(tmp_path / "fmus"), 0)
    obs.close()

    class Clash(LoggerExtension):
        def channels(self, view):
            return [Channel("/walker", "example.Clash", b"{}")]

    obs = McapObserver(tmp_path / "clash.mcap", extensions=(Clash(),))
    with pytest.raises(RecordingError, match="two channels on topic /walker"):
        obs.simulation_initialized(FakeView(tmp_path / "fmus"), 0)
    obs.close()


def test_a_second_sink_gets_what_the_file_gets(tmp_path):
    path = tmp_path / "run.mcap"
    sink = _ListSink()
    obs = McapObserver(path, sinks=(sink,), extensions=(_Speedometer(),))
    drive(obs, FakeView(tmp_path / "fmus"), 250,
          events=[(100, EventLevel.WARNING, "master", "a warning")])
    summary, meta, msgs = read_recording(path)
    assert [(t, lt, d) for t, lt, _, d, _ in msgs] == sink.messages
    assert meta == sink.metadata
    assert {c.id: c.topic for c in summary.channels.values()} == \
        {i: c.topic for i, c in sink.channels.items()}
    for channel in summary.channels.values():
        declared = sink.channels[channel.id]
        assert summary.schemas[channel.schema_id].name == declared.schema_name
        assert summary.schemas[channel.schema_id].data == declared.schema
        assert dict(channel.metadata) == dict(declared.metadata)
    assert sink.flushes >= 3 and sink.closes == 1
    obs.close()
    assert sink.closes == 1


def test_sinks_without_a_file(tmp_path):
    sink = _ListSink()
    drive(McapObserver(None, sinks=(sink,)), FakeView(tmp_path / "fmus"), 10)
    assert {c.topic for c in sink.channels.values()} == {"/log", "/walker", "/human",
                                                         "/controller"}
    assert len(sink.messages) == 3 * 11 + 1 and sink.closes == 1
    assert not list(tmp_path.glob("*.mcap"))
    with pytest.raises(RecordingError, match="nothing to write to"):
        McapObserver(None)


def test_a_late_event_and_the_flushed_time(tmp_path):
    """An event stamped before the last step goes into the file at the step's log time
    (log times never go back), its own time in the message; ``flushed_until_ns`` is the
    last step handed to the operating system (the chunk closes once a second)."""
    view = FakeView(tmp_path / "fmus")
    path = tmp_path / "r.mcap"
    obs = McapObserver(path)
    obs.simulation_initialized(view, 0)
    assert obs.flushed_until_ns == 0
    for k in range(1, 151):
        view.set_time(k * view.step_size_ns)
        obs.step_complete(view, view.step_size_ns, k * view.step_size_ns)
    assert obs.flushed_until_ns == 1_000_000_000
    obs.event_logged(500_000_000, EventLevel.WARNING, "master", "late")
    obs.close()
    _, _, msgs = read_recording(path)
    times = [lt for _, lt, _, _, _ in msgs]
    assert times == sorted(times)
    late = [(lt, json.loads(d)) for t, lt, _, d, _ in msgs
            if t == "/log" and json.loads(d)["message"] == "late"]
    assert late == [(1_500_000_000, {"timestamp": {"sec": 0, "nsec": 500_000_000},
                                     "level": int(EventLevel.WARNING), "message": "late",
                                     "name": "master", "file": "", "line": 0})]
