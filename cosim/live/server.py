"""Live view: a run's channels and messages served to Foxglove over WebSocket.

:class:`LiveServer` is a message sink (:class:`walkassist.recording.sink.MessageSink`)
beside the MCAP file: the logger hands it the same channels and messages
(``add_channel``, ``add_messages``; metadata records are not part of the protocol), and
it publishes them to every connected client with the Foxglove WebSocket protocol,
which Foxglove and Lichtblick speak. The protocol is foxglove-sdk's (the ``foxglove``
package): its server runs in its own threads, outside the GIL, and this module only
hands it bytes.

What a client sees:

- every channel registered so far, with its schema, as soon as it connects (the
  protocol's *advertise*), and each message from the moment it subscribes;
- on subscribing to a latched topic (``latched_topics``, e.g. a scene written once),
  that topic's last message at once, stamped with the latest log time published so
  far, so it arrives in time order; the other clients get it again too (the
  foxglove-sdk Python API cannot address one client), which for a scene only replaces
  what they show by the same;
- the other channels' current state with their next message (a step later);
- the messages at once in a paced run; in a run faster than real time, in bursts at
  most :data:`BURST_S` of wall clock apart (each hand-over to foxglove-sdk wakes its
  sender thread, which then competes with the master for a core);
- the server's time (the protocol's *time* capability): before the messages of a
  burst, the first one's log time, at most every :data:`TIME_PERIOD_S` of wall clock.
  Foxglove and Lichtblick stamp each live message with the latest server time they
  received, so their plots and timeline run on simulation time, at any pace; without
  it they stamp messages with the time they arrived, which at full speed squeezes a
  run into a fraction of a second and under load turns bursts into steps. foxglove-sdk sends the
  time through a client's control queue, drained in random order with its message
  queue (so a message may be stamped with the time sent before its own), and
  disconnects a client whose control queue (``backlog`` long) is full: the period
  bounds that queue's growth to 1/:data:`TIME_PERIOD_S` a second.

A slow client never slows the publisher: foxglove-sdk queues at most ``backlog``
messages per client and, when a client's queue is full, drops its oldest messages to
make room (up to 10 for each new one). How many it drops cannot be known from
foxglove-sdk 0.30: its sink ignores the count its lossy send returns, the Python API
has no per-client queue, drop or delivery figures, and its only sign is an INFO log
"outbox for client ADDR full" that one throttle shared by the whole process lets
through at most once every 30 s, whichever client and server overflowed. So
:attr:`LiveStats.overflows` counts those reports: 0 means no client's queue was full
(in a process whose server is the only one, as the ``walkassist`` commands), n >= 1
that at least one was full in n windows of 30 s; the number of messages lost is not
known. Every message published is counted. A client that vanishes is forgotten.
Lifecycle: ``LiveServer(...)``, :meth:`LiveServer.start` (binds; also on
``with``), any number of ``add_*`` / ``flush`` calls, :meth:`LiveServer.close`
(idempotent).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable, Collection, Iterable, Mapping

import foxglove
from foxglove.websocket import Capability, ServerListener

from ...errors import ConfigurationError

__all__ = ["LiveServer", "LiveStats", "LiveServerError", "parse_address", "overflow_warning",
           "DEFAULT_HOST", "DEFAULT_PORT", "DEFAULT_BACKLOG", "TIME_PERIOD_S", "BURST_S"]

#: Where the server listens unless told otherwise: this machine only.
DEFAULT_HOST = "127.0.0.1"
#: The port Foxglove's and Lichtblick's connection dialogs propose.
DEFAULT_PORT = 8765
#: Messages queued per client before the oldest are dropped (foxglove-sdk's default).
DEFAULT_BACKLOG = 1024
#: Shortest wall-clock interval between two time messages [s]: each step's time at real
#: time with 10 ms steps; a client must stall for backlog * TIME_PERIOD_S (10 s) before
#: its control queue is full and foxglove-sdk disconnects it.
TIME_PERIOD_S = 0.01
#: Longest wall-clock time a message waits in the sink [s]: a run faster than real time
#: hands its messages to the server in bursts at most this far apart, since each
#: hand-over wakes foxglove-sdk's sender thread, which then competes with the master for
#: a core (a paced run's steps are further apart: each goes out at once).
BURST_S = 0.005

#: The loggers through which foxglove-sdk reports a client's full outbox and its
#: connections (``foxglove.set_log_level`` forwards its Rust logs to them).
_SDK_LOGGER = "foxglove"
_OVERFLOW_TEXT = "outbox for client"
_REGISTERED_TEXT = "Registered client"


class LiveServerError(ConfigurationError):
    """The live server cannot listen where it was asked to (port in use, bad host)."""


def parse_address(text: str | int, *, default_host: str = DEFAULT_HOST) -> tuple[str, int]:
    """``"[HOST:]PORT"`` -> ``(host, port)``; the host defaults to loopback.

    ``"8765"`` -> ``("127.0.0.1", 8765)``, ``"0.0.0.0:9000"`` -> ``("0.0.0.0", 9000)``,
    ``"[::1]:8765"`` -> ``("::1", 8765)``. Port 0 asks the system for a free one.

    Raises
    ------
    LiveServerError
        Not of that form, or a port outside 0..65535.
    """
    raw = str(text).strip()
    host, sep, port_text = raw.rpartition(":")
    if not sep:
        host = default_host
    host = host.strip("[]") or default_host
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise LiveServerError(f"--live {raw!r}: expected [HOST:]PORT with a port in 0..65535")
    return host, port


@dataclass
class LiveStats:
    """What the live server did.

    Attributes
    ----------
    address : str
        ``ws://host:port`` it listened on.
    messages : int
        Messages published (each to every subscribed client).
    replays : int
        Latched messages sent again to a client that subscribed late.
    clients : int
        Clients that connected.
    overflows : int
        foxglove-sdk's reports that a client's queue was full, so that it dropped that
        client's oldest messages: at most one per 30 s for the whole process (see the
        module docstring); not the number of messages dropped, which it does not give.
    """

    address: str = ""
    messages: int = 0
    replays: int = 0
    clients: int = 0
    overflows: int = 0

    def summary(self) -> dict:
        """JSON-ready dict."""
        return {"address": self.address, "messages": self.messages,
                "replays": self.replays, "clients": self.clients,
                "overflows": self.overflows}


def overflow_warning(overflows: int) -> str | None:
    """The line a command prints for :attr:`LiveStats.overflows` (None for 0)."""
    if not overflows:
        return None
    return (f"live: a client fell more than its queue behind and lost its oldest messages "
            f"({overflows} report(s) from foxglove-sdk, which reports at most once per "
            "30 s and does not count the messages it drops)")


class _SdkLog(logging.Handler):
    """Counts foxglove-sdk's reports of connections and full outboxes."""

    def __init__(self, stats: LiveStats) -> None:
        super().__init__(logging.INFO)
        self.stats = stats

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if text.startswith(_OVERFLOW_TEXT):
            self.stats.overflows += 1
        elif text.startswith(_REGISTERED_TEXT):
            self.stats.clients += 1


class _Listener(ServerListener):
    """Replays a latched topic's last message when a client subscribes to it."""

    def __init__(self, server: "LiveServer") -> None:
        self.server = server

    def on_subscribe(self, client, channel) -> None:  # noqa: D102 (foxglove's protocol)
        self.server._subscribed.set()
        self.server._replay(channel.id)


class LiveServer:
    """A Foxglove WebSocket server fed as a message sink (see the module docstring).

    Parameters
    ----------
    host : str, default ``"127.0.0.1"``
        Address to listen on (loopback: this machine only).
    port : int, default 8765
        0 picks a free port (see :attr:`port`).
    name : str, default ``"walkassist"``
        The server's name shown by the clients.
    latched_topics : collection of str, optional
        Topics whose last message a late subscriber gets at once.
    backlog : int, default 1024
        Messages queued per client; a client further behind loses the oldest.
    clock : callable, default ``time.perf_counter``
        The wall clock [s] that spaces the bursts and the time messages (a test gives
        one it advances itself).

    Raises
    ------
    LiveServerError
        From :meth:`start`: the port is in use or the host cannot be bound.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 name: str = "walkassist", latched_topics: Collection[str] = (),
                 backlog: int = DEFAULT_BACKLOG,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        if backlog < 1:
            raise LiveServerError(f"backlog {backlog}: must be >= 1")
        self.host = host
        self.requested_port = int(port)
        self.name = name
        self.latched_topics = frozenset(latched_topics)
        self.backlog = int(backlog)
        self._clock = clock
        self.stats = LiveStats()
        self._context = foxglove.Context()
        self._server = None
        self._handler: _SdkLog | None = None
        #: our channel id -> the SDK's channel (its ``base``: fewer Python layers per call)
        self._channels: dict[int, object] = {}
        self._keep: list[foxglove.Channel] = []
        #: SDK channel id -> our channel id, of latched topics
        self._latched: dict[int, int] = {}
        self._latched_ids: set[int] = set()
        #: our channel id -> last message of a latched topic
        self._last: dict[int, bytes] = {}
        #: the latest log time handed to the server [ns]
        self._latest_ns = 0
        #: the last time sent [ns] (-1: none yet) and when the next may go [s of the clock]
        self._time_ns = -1
        self._next_time_wall = 0.0
        #: (channel id, data, log time [ns]) not handed to the server yet, and when the
        #: next burst may go [s of the clock]
        self._pending: list[tuple[int, bytes, int]] = []
        self._next_burst = 0.0
        self._subscribed = threading.Event()
        self._closed = False

    # -- lifecycle ---------------------------------------------------------------

    def start(self) -> "LiveServer":
        """Listen; return self. Starting twice is a no-op."""
        if self._server is not None or self._closed:
            return self
        self._handler = _SdkLog(self.stats)
        sdk_log = logging.getLogger(_SDK_LOGGER)
        self._log_state = (sdk_log.propagate, sdk_log.level)
        sdk_log.addHandler(self._handler)
        sdk_log.propagate = False  # counted here, not printed
        if sdk_log.level == logging.NOTSET or sdk_log.level > logging.INFO:
            sdk_log.setLevel(logging.INFO)
        root = logging.getLogger()
        configured = list(root.handlers)
        foxglove.set_log_level(logging.INFO)
        # set_log_level configures the root logger (logging.basicConfig) when nothing
        # did: every other logger's records would print twice (the commands' own line
        # and a time-stamped copy); the application configures logging, not the SDK
        for handler in [h for h in root.handlers if h not in configured]:
            root.removeHandler(handler)
        try:
            self._server = foxglove.start_server(
                name=self.name, host=self.host, port=self.requested_port,
                context=self._context, server_listener=_Listener(self),
                capabilities=[Capability.Time], message_backlog_size=self.backlog)
        except RuntimeError as err:
            self._detach_log()
            raise LiveServerError(f"cannot serve on {self.host}:{self.requested_port}: "
                                  f"{str(err).removeprefix('FoxgloveError: ')}") from err
        self.stats.address = self.url
        return self

    @property
    def port(self) -> int:
        """The port listened on (the system's choice when 0 was asked for)."""
        return self.requested_port if self._server is None else int(self._server.port)

    @property
    def url(self) -> str:
        """``ws://host:port``."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def wait_for_subscriber(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for a client's first subscription; True if one came."""
        return self._subscribed.wait(timeout)

    def close(self) -> None:
        """Stop the server and disconnect the clients. Idempotent."""
        if self._closed:
            return
        self._hand_over(self._clock())
        self._closed = True
        server, self._server = self._server, None
        if server is not None:
            server.stop()
        for channel in self._keep:
            channel.close()
        self._detach_log()

    def _detach_log(self) -> None:
        if self._handler is not None:
            sdk_log = logging.getLogger(_SDK_LOGGER)
            sdk_log.removeHandler(self._handler)
            sdk_log.propagate, level = self._log_state
            sdk_log.setLevel(level)
            self._handler = None

    def __enter__(self) -> "LiveServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the sink (recording.sink.MessageSink) ------------------------------------

    def add_channel(self, channel_id: int, channel) -> None:
        """Advertise ``channel`` to the clients under the logger's ``channel_id``.

        ``channel`` has ``topic``, ``schema_name``, ``schema`` (bytes) and ``metadata``
        (a :class:`walkassist.recording.format.Channel`); ``message_encoding`` and
        ``schema_encoding`` when it has them, else ``"json"`` and ``"jsonschema"``.
        """
        schema = None
        if channel.schema_name:
            schema = foxglove.Schema(
                name=channel.schema_name,
                encoding=getattr(channel, "schema_encoding", "jsonschema"),
                data=bytes(channel.schema))
        sdk_channel = foxglove.Channel(
            channel.topic, schema=schema,
            message_encoding=getattr(channel, "message_encoding", "json"),
            context=self._context,
            metadata={str(k): str(v) for k, v in (channel.metadata or {}).items()})
        self._keep.append(sdk_channel)
        self._channels[channel_id] = sdk_channel.base
        if channel.topic in self.latched_topics:
            self._latched[sdk_channel.id()] = channel_id
            self._latched_ids.add(channel_id)

    def add_messages(self, time_ns: int, messages: Iterable[tuple[int, bytes]]) -> None:
        """Publish messages ``(channel_id, data)`` of one time [ns] (log time), at once
        or with the next burst (:data:`BURST_S`)."""
        if self._closed:
            return
        latched = self._latched_ids
        pending = self._pending
        for channel_id, data in messages:
            if channel_id in latched:
                self._last[channel_id] = data
            pending.append((channel_id, data, time_ns))
        now = self._clock()
        if now >= self._next_burst:
            self._next_burst = now + BURST_S
            self._hand_over(now)

    def _hand_over(self, now: float) -> None:
        """Give the pending messages to the server, preceded (at most every
        :data:`TIME_PERIOD_S`) by the time of the first of them: a viewer stamps each
        with the latest time it received, never a later one than the message's own."""
        pending = self._pending
        if not pending:
            return
        first_ns = pending[0][2]
        if first_ns > self._time_ns and self._server is not None and \
                now >= self._next_time_wall:
            self._next_time_wall = now + TIME_PERIOD_S
            self._time_ns = first_ns
            self._server.broadcast_time(first_ns)
        channels = self._channels
        for channel_id, data, time_ns in pending:
            channels[channel_id].log(data, time_ns)
        self._latest_ns = max(self._latest_ns, pending[-1][2])
        self.stats.messages += len(pending)
        pending.clear()

    def add_metadata(self, name: str, record: Mapping[str, str]) -> None:
        """Metadata records have no place in the WebSocket protocol: ignored."""

    def flush(self) -> None:
        """Publish the messages waiting for the next burst."""
        if not self._closed:
            self._hand_over(self._clock())

    # -- latching ----------------------------------------------------------------

    def _replay(self, sdk_channel_id: int) -> None:
        """A client subscribed to an SDK channel: send a latched topic's last message."""
        channel_id = self._latched.get(sdk_channel_id)
        if channel_id is None or self._closed:
            return
        data = self._last.get(channel_id)
        if data is None:
            return
        self._channels[channel_id].log(data, self._latest_ns)
        self.stats.replays += 1
