"""cosim/live/cli_serve.py: ``walkassist serve`` replays a real recording to WebSocket clients
on 127.0.0.1, paced, with the recording's channels and schemas."""

from __future__ import annotations

import json
import time

from foxglove_ws import FoxgloveClient
from live_support import Background, paper_fmu_dir, paper_recording  # noqa: F401
from walkassist import cli
from walkassist.recording.replay import open_replay

FACTOR = 2.0  # 9.45 s of simulation in about 4.7 s


def test_serve_replays_channels_schemas_and_messages_in_order(paper_recording):
    replay = open_replay(paper_recording)
    recorded = {c.topic: c for c in replay.channels.values()}
    n_steps = recorded["/walker"].messages
    with Background("serve", str(paper_recording), "--live", "127.0.0.1:0",
                    "--realtime", str(FACTOR), "--wait", "--json") as run:
        url = run.wait_url()
        with FoxgloveClient(url) as first:
            assert first.wait_channels(recorded)
            for topic, channel in recorded.items():
                advertised = first.channels[topic]
                assert advertised["schemaName"] == channel.schema_name
                assert advertised["schema"].encode() == channel.schema
                assert advertised["encoding"] == channel.message_encoding
            first.subscribe(sorted(recorded))
            start = time.perf_counter()
            # a second client at simulated t = 3 s (once the first has seen it)
            assert first.pump(30, until=lambda: first.on("/walker") and
                              first.on("/walker")[-1].log_time >= 3_000_000_000)
            with FoxgloveClient(url) as late:
                assert late.wait_channels(["/scene", "/walker"])
                late.subscribe(["/scene", "/walker"])
                assert late.pump(5, until=lambda: late.on("/scene"))
                assert late.on("/scene")[0].data["entities"]
                joined = late.on("/scene")[0].log_time
                late.pump(1.0)
            first.pump(30, until=lambda: run.process.poll() is not None)
            wall = time.perf_counter() - start
        status, out, err = run.finish()
    assert status == 0, err
    simulated = (replay.end_time - replay.start_time) * 1e-9
    simulated_ns = replay.end_time - replay.start_time
    summary = json.loads(out)
    walker = first.on("/walker")
    assert len(walker) >= 0.9 * n_steps, (len(walker), n_steps)
    times = [m.log_time for m in first.received]
    assert times == sorted(times)
    assert all(abs(m.data["t"] * 1e9 - m.log_time) < 1e3 for m in walker)  # decoded
    assert first.on("/scene") and first.on("/controller/plan")
    # the late client joined after t = 3 s and got the scene then, in time order
    assert 3.0e9 <= joined < simulated_ns
    assert all(m.log_time >= joined for m in late.on("/walker"))
    # paced: 9.45 s at x2 takes 4.7 s at least (never ahead of the clock; how late a
    # loaded machine makes it is the summary's worst_lag, not a bound here)
    assert summary["realtime"]["wall_time"] >= simulated / FACTOR - 1e-9
    assert wall > 0.8 * simulated / FACTOR
    # the first client subscribed before the scene was published: one replay, the late one's
    assert summary["live"]["clients"] == 2 and summary["live"]["replays"] == 1
    assert len(first.on("/scene")) == 2  # its own and the late client's replay


def test_serve_bad_input_exit_2(tmp_path, capsys):
    assert cli.main(["serve", str(tmp_path / "missing.mcap"), "--live", "0"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert cli.main(["serve", str(tmp_path / "missing.mcap"), "--realtime", "0"]) == 2
    assert "real-time factor" in capsys.readouterr().err
