"""app/cli_run.py: ``walkassist run --live`` and ``--realtime`` end to end, with the real
FMUs and WebSocket clients on 127.0.0.1."""

from __future__ import annotations

import json
import socket

import pytest
from mcap.reader import make_reader

from foxglove_ws import FoxgloveClient
from live_support import Background, paper_fmu_dir  # noqa: F401 (fixture)
from walkassist import cli

STOP = 5.0  # [s] simulated, paced at real time


def _recorded(path):
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = summary.statistics.channel_message_counts
    return {c.topic: (summary.schemas[c.schema_id], counts.get(cid, 0))
            for cid, c in summary.channels.items()}


def test_live_run_serves_the_recording_s_channels_to_several_clients(paper_fmu_dir, tmp_path):
    out = tmp_path / "live.mcap"
    with Background("run", "--scenario", "paper-flat-16", "--fmu-dir", str(paper_fmu_dir),
                    "--stop-time", str(STOP), "--realtime", "1.0", "--live", "127.0.0.1:0",
                    "--out", str(out), "--json") as run:
        url = run.wait_url()
        with FoxgloveClient(url) as first, FoxgloveClient(url, max_queue=1) as stalled:
            assert first.wait_channels(["/walker", "/human", "/controller", "/scene",
                                        "/tf", "/log"], 60)
            first.subscribe(sorted(first.channels))
            assert stalled.wait_channels(["/walker"], 10)
            stalled.subscribe(sorted(stalled.channels))  # and never reads again
            # a third client at t = 3 s of simulated time
            assert first.pump(30, until=lambda: first.on("/walker") and
                              first.on("/walker")[-1].log_time >= 3_000_000_000)
            with FoxgloveClient(url) as late:
                assert late.wait_channels(["/scene", "/walker"])
                late.subscribe(["/scene", "/walker"])
                assert late.pump(5, until=lambda: late.on("/scene") and late.on("/walker"))
            first.pump(60, until=lambda: run.process.poll() is not None)
        status, stdout, stderr = run.finish()
    assert status == 0, stderr
    summary = json.loads(stdout)
    recorded = _recorded(out)                       # the MCAP is still written
    # the advertised channels are the recording's, with the same schemas
    assert set(first.channels) == set(recorded)
    for topic, (schema, _) in recorded.items():
        assert first.channels[topic]["schemaName"] == schema.name
        assert first.channels[topic]["schema"].encode() == schema.data
    # >= 90 % of the step messages, decoded, in time order
    n_steps = recorded["/walker"][1]
    walker = first.on("/walker")
    assert len(walker) >= 0.9 * n_steps, (len(walker), n_steps)
    assert all(abs(m.data["t"] * 1e9 - m.log_time) < 1e3 for m in walker)
    assert len(first.on("/controller")) >= 0.9 * recorded["/controller"][1]
    times = [m.log_time for m in first.received]
    assert times == sorted(times)
    # the client that came at t = 3 s got the scene at once, stamped in time order
    scene = late.on("/scene")[0]
    assert scene.data["entities"] and scene.log_time >= 3_000_000_000
    assert late.on("/walker")[0].log_time >= scene.log_time - 10_000_000
    # the client that stopped reading did not stall the paced run: every step was paced
    # and published to the reading client (counted above) while the stalled one read
    # nothing; paced at real time, the run never went ahead of the wall clock (how far
    # behind it fell depends on the machine: the summary's worst_lag and late_steps)
    pace = summary["realtime"]
    assert pace["simulated_time"] == pytest.approx(STOP)
    assert pace["steps"] == n_steps - 1 and pace["wall_time"] >= STOP - 1e-9, pace
    assert not stalled.received
    assert summary["live"]["clients"] == 3
    assert summary["live"]["replays"] >= 1
    assert summary["live"]["messages"] >= sum(n for _, n in recorded.values()) - 5


def test_live_port_in_use_exit_2(paper_fmu_dir, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        status = cli.main(["run", "--scenario", "paper-flat-16", "--fmu-dir",
                           str(paper_fmu_dir), "--no-log", "--live", f"127.0.0.1:{port}"])
    assert status == 2
    err = capsys.readouterr().err
    assert f"127.0.0.1:{port}" in err and "in use" in err and len(err.splitlines()) == 1


def test_realtime_1_on_paper_flat_16(paper_fmu_dir, capsys):
    stop = 3.0
    status = cli.main(["run", "--scenario", "paper-flat-16", "--fmu-dir", str(paper_fmu_dir),
                       "--stop-time", str(stop), "--realtime", "1.0", "--no-log"])
    assert status == 0
    out = capsys.readouterr().out
    line = next(line for line in out.splitlines() if line.startswith("paced x1"))
    assert "worst lag" in line
    wall = float(line.split(": ")[1].split(" s wall")[0])
    # never ahead of the wall clock (how late a loaded machine makes it is what the
    # line's "worst lag" reports, not a test's bound)
    assert wall >= stop - 5e-4, line  # printed to the millisecond


@pytest.mark.parametrize("factor", ["0", "-0.5"])
def test_realtime_factor_not_positive_exit_2(paper_fmu_dir, capsys, factor):
    assert cli.main(["run", "--scenario", "paper-flat-16", "--fmu-dir", str(paper_fmu_dir),
                     "--no-log", "--realtime", factor]) == 2
    assert "real-time factor" in capsys.readouterr().err


def test_live_without_a_recording(paper_fmu_dir, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", "--scenario", "paper-flat-16", "--fmu-dir", str(paper_fmu_dir),
                     "--stop-time", "0.5", "--no-log", "--live", "127.0.0.1:0",
                     "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["recording"] is None and not list(tmp_path.rglob("*.mcap"))
    # 51 steps of 3 component messages, the Foxglove topics, the scene and the log
    assert summary["live"]["messages"] > 3 * 51
    assert summary["live"]["address"].startswith("ws://127.0.0.1:")
    assert "live: ws://127.0.0.1:" in captured.err
