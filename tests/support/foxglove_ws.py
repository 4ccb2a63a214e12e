"""A small Foxglove WebSocket client for the tests (the ``websockets`` package).

It speaks the client side of the protocol as Foxglove and Lichtblick do: it offers
the subprotocols ``foxglove.sdk.v1`` and ``foxglove.websocket.v1``, reads the server
info and the channel advertisements, subscribes, and decodes binary message data
(opcode 1: subscription id uint32, log time uint64 [ns], payload) and the server's time
(opcode 2: uint64 [ns]). Every loop is bounded
by a deadline; it connects to loopback addresses only.
"""

from __future__ import annotations

import contextlib
import json
import struct
import time
from dataclasses import dataclass, field
from urllib.parse import urlparse

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

__all__ = ["FoxgloveClient", "Received", "SUBPROTOCOLS"]

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
_MESSAGE_DATA = 0x01
_TIME = 0x02
_HEAD = struct.Struct("<BIQ")
_TIME_HEAD = struct.Struct("<BQ")
_LOOPBACK = ("127.0.0.1", "localhost", "::1")


@dataclass
class Received:
    """One message: topic, log time [ns], decoded JSON, wall time of arrival [s]."""

    topic: str
    log_time: int
    data: object
    wall: float


@dataclass
class FoxgloveClient:
    """``with FoxgloveClient(url) as c: c.wait_channels(...); c.subscribe(...)``."""

    url: str
    open_timeout: float = 10.0
    #: frames the library reads ahead of :meth:`pump`; a small number makes a client
    #: that stops pumping stop reading its socket (None: read everything ahead)
    max_queue: int | None = None
    channels: dict = field(default_factory=dict)
    server_info: dict | None = None
    received: list = field(default_factory=list)
    #: the server's time messages [ns], in the order received
    times: list = field(default_factory=list)
    #: per message of ``received``: the latest server time received before it [ns]
    #: (None before the first), as Foxglove stamps a live message
    stamps: list = field(default_factory=list)

    def __post_init__(self) -> None:
        host = urlparse(self.url).hostname
        if host not in _LOOPBACK:
            raise ValueError(f"tests connect to loopback only, not {host}")
        self._ws = None
        self._stack = contextlib.ExitStack()
        self._subs: dict[int, str] = {}

    def __enter__(self) -> "FoxgloveClient":
        self._ws = self._stack.enter_context(connect(
            self.url, subprotocols=list(SUBPROTOCOLS), compression=None,
            open_timeout=self.open_timeout, close_timeout=2, max_size=None,
            max_queue=self.max_queue))
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._ws = None
        self._stack.close()

    @property
    def subprotocol(self) -> str | None:
        return self._ws.subprotocol

    def _handle(self, frame) -> None:
        if isinstance(frame, bytes):
            if frame and frame[0] == _MESSAGE_DATA:
                _, sub, log_time = _HEAD.unpack_from(frame)
                self.received.append(Received(self._subs.get(sub, "?"), log_time,
                                              json.loads(frame[_HEAD.size:]),
                                              time.perf_counter()))
                self.stamps.append(self.times[-1] if self.times else None)
            elif frame and frame[0] == _TIME:
                self.times.append(_TIME_HEAD.unpack_from(frame)[1])
            return
        msg = json.loads(frame)
        if msg.get("op") == "serverInfo":
            self.server_info = msg
        elif msg.get("op") == "advertise":
            for channel in msg["channels"]:
                self.channels[channel["topic"]] = channel

    def pump(self, seconds: float, *, until=None) -> bool:
        """Read frames for up to ``seconds``, or until ``until()`` is true (then True)."""
        deadline = time.monotonic() + seconds
        while True:
            if until is not None and until():
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                self._handle(self._ws.recv(timeout=min(left, 0.5)))
            except TimeoutError:
                continue
            except ConnectionClosed:
                return until is not None and until()

    def wait_channels(self, topics, seconds: float = 10.0) -> bool:
        """Read until every topic of ``topics`` is advertised."""
        return self.pump(seconds, until=lambda: set(topics) <= set(self.channels))

    def subscribe(self, topics) -> None:
        """Subscribe to advertised ``topics`` (subscription ids 1, 2, ...)."""
        subs = []
        for topic in topics:
            sub = len(self._subs) + 1
            self._subs[sub] = topic
            subs.append({"id": sub, "channelId": self.channels[topic]["id"]})
        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def on(self, topic: str) -> list:
        """The messages received on ``topic``."""
        return [r for r in self.received if r.topic == topic]
