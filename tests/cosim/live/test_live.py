"""cosim/live/server.py: the Foxglove WebSocket sink, with a real client on 127.0.0.1."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from foxglove_ws import FoxgloveClient
from walkassist.cosim.live.server import (BURST_S, TIME_PERIOD_S, LiveServer, LiveServerError,
                                          overflow_warning, parse_address)
from walkassist.errors import ConfigurationError

SCHEMA = json.dumps({"type": "object", "properties": {"t": {"type": "number"}}}).encode()


@dataclass(frozen=True)
class Channel:
    """A channel as a logger declares it (recording.format.Channel's fields)."""

    topic: str
    schema_name: str
    schema: bytes
    metadata: dict = field(default_factory=dict)


STEP, SCENE = 1, 2


class FakeClock:
    """A wall clock for the server that moves only when the test moves it [s]."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def _server(**kw) -> LiveServer:
    live = LiveServer("127.0.0.1", 0, **kw).start()
    live.add_channel(STEP, Channel("/a", "walkassist.a", SCHEMA, {"component": "a"}))
    live.add_channel(SCENE, Channel("/scene", "foxglove.SceneUpdate", b"{}"))
    return live


@pytest.mark.parametrize("text, expected", [
    ("8765", ("127.0.0.1", 8765)), ("0", ("127.0.0.1", 0)),
    ("0.0.0.0:9000", ("0.0.0.0", 9000)), ("[::1]:8765", ("::1", 8765)),
    (":8000", ("127.0.0.1", 8000)),
])
def test_parse_address(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["", "abc", "host:", "70000", "-1", "h:p"])
def test_parse_address_rejects(text):
    with pytest.raises(LiveServerError, match="HOST:]PORT"):
        parse_address(text)


def test_port_in_use_is_a_configuration_error():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        live = LiveServer("127.0.0.1", port)
        with pytest.raises(ConfigurationError, match=f"127.0.0.1:{port}.*in use"):
            live.start()
        live.close()
        live.close()  # twice is safe


def test_channels_schemas_and_messages_in_order():
    with _server() as live, FoxgloveClient(live.url) as client:
        assert client.wait_channels(["/a", "/scene"])
        advertised = client.channels["/a"]
        assert advertised["schemaName"] == "walkassist.a"
        assert advertised["schemaEncoding"] == "jsonschema"
        assert json.loads(advertised["schema"]) == json.loads(SCHEMA)
        assert advertised["encoding"] == "json"
        assert client.server_info["name"] == "walkassist"
        client.subscribe(["/a"])
        assert live.wait_for_subscriber(10)
        for i in range(200):
            live.add_messages(i * 10_000_000, [(STEP, b'{"t":%.2f}' % (i * 0.01))])
        live.flush()  # the last burst (BURST_S)
        assert client.pump(10, until=lambda: len(client.on("/a")) == 200)
        got = client.on("/a")
        assert [m.log_time for m in got] == [i * 10_000_000 for i in range(200)]
        assert [m.data["t"] for m in got] == pytest.approx([i * 0.01 for i in range(200)])
        assert live.stats.messages == 200 and live.stats.clients == 1


def test_a_fast_run_hands_its_messages_over_in_bursts():
    # faster than real time the sink holds messages for at most BURST_S of wall clock:
    # the next message after that takes the held ones along, without a flush (the
    # server's clock is the test's: nothing here depends on the machine's speed)
    clock = FakeClock()
    with _server(clock=clock) as live, FoxgloveClient(live.url) as client:
        assert client.wait_channels(["/a"])
        client.subscribe(["/a"])
        assert live.wait_for_subscriber(10)
        live.add_messages(0, [(STEP, b'{"t":0}')])  # the first goes at once
        for i in range(1, 20):
            clock.now += BURST_S / 20  # still within the burst
            live.add_messages(i, [(STEP, b'{"t":%d}' % i)])
        assert client.pump(10, until=lambda: len(client.on("/a")) >= 1)
        assert live.stats.messages == 1  # the rest wait for the next burst
        clock.now += BURST_S  # past it
        live.add_messages(20, [(STEP, b'{"t":20}')])
        assert live.stats.messages == 21
        assert client.pump(10, until=lambda: len(client.on("/a")) == 21)
        assert [m.log_time for m in client.on("/a")] == list(range(21))


def test_clients_get_the_simulation_time_with_its_messages():
    """The time capability: a viewer stamps each message with the latest server time it
    received, so a live plot runs on simulation time, not on the time of arrival.

    The server sends a step's time before its messages, at most once a TIME_PERIOD_S of
    its clock (here the test's, moved 1.5 periods a step: every step's time goes).
    foxglove-sdk sends the time and the messages through two queues that it drains in
    random order, so a message may come just before its step's time and is stamped with
    the step before: the test sends the next step once the client has this one's
    message and time (bound by what arrived, not by how long the machine took), so a
    stamp is the message's own step or the one before, never a later one.
    """
    step_ns = 10_000_000
    clock = FakeClock()
    with _server(clock=clock) as live, FoxgloveClient(live.url) as client:
        assert client.wait_channels(["/a"])
        assert "time" in client.server_info["capabilities"]
        client.subscribe(["/a"])
        assert live.wait_for_subscriber(10)
        for i in range(100):
            clock.now += 1.5 * TIME_PERIOD_S
            live.add_messages(i * step_ns, [(STEP, b'{"t":%.2f}' % (i * 0.01))])
            assert client.pump(10, until=lambda: len(client.on("/a")) == i + 1
                               and client.times[-1:] == [i * step_ns])
        assert client.times == [i * step_ns for i in range(100)]
        offsets = [(m.log_time - stamp) // step_ns
                   for m, stamp in zip(client.received, client.stamps) if stamp is not None]
        assert len(offsets) >= 99 and set(offsets) <= {0, 1}, offsets


def test_the_time_goes_at_most_once_a_period_so_a_burst_disconnects_no_one():
    clock = FakeClock()
    with _server(backlog=64, clock=clock) as live, FoxgloveClient(live.url) as client:
        assert client.wait_channels(["/a"])
        client.subscribe(["/a"])
        assert live.wait_for_subscriber(10)
        # far more steps than the control queue holds (64), in 30 periods of the clock:
        # at most 31 times go, however slowly the client reads, and it stays connected
        for i in range(3000):
            clock.now += TIME_PERIOD_S / 100
            live.add_messages(i * 1_000_000, [(STEP, b'{"t":0}')])
        live.flush()
        assert client.pump(30, until=lambda: client.on("/a")
                           and client.on("/a")[-1].log_time == 2999 * 1_000_000)
        assert 1 <= len(client.times) <= 31


def test_late_subscriber_gets_the_latched_topic_in_time_order():
    with _server(latched_topics={"/scene"}) as live:
        live.add_messages(0, [(SCENE, b'{"entities":["terrain"]}')])
        for i in range(1, 50):
            live.add_messages(i * 10_000_000, [(STEP, b'{"t":%.2f}' % (i * 0.01))])
        live.flush()
        with FoxgloveClient(live.url) as late:
            assert late.wait_channels(["/a", "/scene"])
            late.subscribe(["/scene", "/a"])
            assert late.pump(5, until=lambda: late.on("/scene"))
            scene = late.on("/scene")
            assert scene[0].data == {"entities": ["terrain"]}
            assert scene[0].log_time == 49 * 10_000_000  # the latest time, not 0
            live.add_messages(50 * 10_000_000, [(STEP, b'{"t":0.50}')])
            live.flush()
            assert late.pump(5, until=lambda: late.on("/a"))
            assert late.on("/a")[0].log_time >= scene[0].log_time
        assert live.stats.replays == 1


def test_a_client_that_stops_reading_does_not_block_the_publisher():
    with _server(backlog=64) as live:
        with FoxgloveClient(live.url, max_queue=1) as stalled, \
                FoxgloveClient(live.url) as reader:
            for c in (stalled, reader):
                assert c.wait_channels(["/a"])
                c.subscribe(["/a"])
            reader.pump(0.5)
            payload = b'{"t":0,"pad":"' + b"x" * 4000 + b'"}'
            for i in range(5000):  # 20 MB: far more than the sockets' buffers
                live.add_messages(i, [(STEP, payload)])
            live.flush()
            reader.pump(30, until=lambda: reader.on("/a") and
                        reader.on("/a")[-1].log_time == 4999)
        # the publisher never waited for the stalled client: a send blocked on it would
        # never have returned (it read nothing at all), so publishing 5000 messages to
        # the end is the proof; how fast is bench/live.py's business
        assert not stalled.received
        assert reader.on("/a")[-1].log_time == 4999
        assert live.stats.messages == 5000


def test_a_client_that_vanishes_mid_stream_breaks_nothing():
    support = str(Path(__file__).resolve().parents[2] / "support")
    script = ("import sys; sys.path.insert(0, %r)\n"
              "from foxglove_ws import FoxgloveClient\n"
              "with FoxgloveClient(sys.argv[1]) as c:\n"
              "    c.wait_channels(['/a']); c.subscribe(['/a']); print('in', flush=True)\n"
              "    c.pump(60)\n" % support)
    # a backlog above the 3000 messages: the reader loses none, however slowly it reads
    with _server(backlog=4096) as live, FoxgloveClient(live.url) as reader:
        assert reader.wait_channels(["/a"])
        reader.subscribe(["/a"])
        assert live.wait_for_subscriber(10)
        doomed = subprocess.Popen([sys.executable, "-c", script, live.url],
                                  stdout=subprocess.PIPE, text=True)
        try:
            assert doomed.stdout.readline().strip() == "in"
            for i in range(3000):
                if i == 1000:
                    doomed.kill()  # gone without closing: no close frame, a reset socket
                    doomed.wait(10)
                live.add_messages(i, [(STEP, b'{"t":%d}' % i)])
                if i % 100 == 0:
                    reader.pump(0.01)
            live.flush()
            assert reader.pump(10, until=lambda: reader.on("/a") and
                               reader.on("/a")[-1].log_time == 2999)
        finally:
            if doomed.poll() is None:
                doomed.kill()
                doomed.wait(10)
    got = [m.log_time for m in reader.on("/a")]
    assert got == list(range(3000))
    assert live.stats.messages == 3000 and live.stats.clients == 2


def test_the_overflow_warning_says_what_the_count_is():
    assert overflow_warning(0) is None
    text = overflow_warning(3)
    assert "3 report(s)" in text and "does not count" in text and "30 s" in text


def test_the_sdk_leaves_the_logging_configuration_alone():
    # foxglove.set_log_level runs logging.basicConfig when nothing configured the root
    # logger: the commands' log lines came out twice (theirs and a time-stamped copy)
    script = ("import logging, sys\n"
              "from walkassist.cosim.live.server import LiveServer\n"
              "log = logging.getLogger('walkassist')\n"
              "log.addHandler(logging.StreamHandler(sys.stderr))\n"
              "with LiveServer('127.0.0.1', 0):\n"
              "    log.warning('one line')\n"
              "print(len(logging.getLogger().handlers))\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("one line") == 1, out.stderr
    assert out.stdout.strip() == "0"
