"""A recording's channels and messages as they were written, for replaying them.

:func:`open_replay` reads an MCAP file's channels (with their schemas and message
counts) and :meth:`Replay.messages` yields its messages in the order of the file, which
for a walkassist recording is log-time order. Like :func:`.reader.load_run` it reads
the file linearly, so a recovered or truncated file replays up to its last complete
record (:attr:`Replay.truncated`). The data are the recorded bytes, not decoded: a
replay publishes exactly what the run published.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Iterator, Mapping

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from ..errors import RecordingError
from .reader import _check_path, _truncation_errors

__all__ = ["ReplayChannel", "ReplayMessage", "Replay", "open_replay"]


@dataclass(frozen=True)
class ReplayChannel:
    """A recorded channel and its schema.

    Attributes
    ----------
    id : int
        The channel id in the file.
    topic, message_encoding : str
    metadata : Mapping[str, str]
    schema_name, schema_encoding : str
        ``""`` for a channel without a schema.
    schema : bytes
        The schema's data (a JSON Schema for a walkassist recording).
    messages : int
        Messages on the channel in the file.
    """

    id: int
    topic: str
    message_encoding: str
    metadata: Mapping[str, str]
    schema_name: str
    schema_encoding: str
    schema: bytes
    messages: int


@dataclass(frozen=True)
class ReplayMessage:
    """One recorded message: ``channel_id``, ``log_time`` and ``publish_time`` [ns],
    ``data`` (the recorded bytes)."""

    channel_id: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass(frozen=True)
class Replay:
    """A recording opened for replay (see :func:`open_replay`).

    Attributes
    ----------
    path : str
    channels : Mapping[int, ReplayChannel]
        By channel id, in the order of the file.
    start_time, end_time : int
        Log time of the first and the last message [ns] (0 without messages).
    truncated : bool
        The file ends inside a record: the messages before it are replayed.
    """

    path: str
    channels: Mapping[int, ReplayChannel]
    start_time: int
    end_time: int
    truncated: bool

    def messages(self) -> Iterator[ReplayMessage]:
        """The messages in the order of the file (reads the file again)."""
        for record in _records(self.path)[0]:
            if isinstance(record, Message) and record.channel_id in self.channels:
                yield ReplayMessage(record.channel_id, record.log_time,
                                    record.publish_time, bytes(record.data))


def _records(path: str):
    """(an iterator of the file's records, a list that gets True when it is cut)."""
    cut: list[bool] = []

    def walk():
        with open(path, "rb") as stream:
            reader = StreamReader(stream, record_size_limit=1 << 30)
            try:
                yield from reader.records
            except _truncation_errors():
                cut.append(True)
    return walk(), cut


def open_replay(path: str | os.PathLike) -> Replay:
    """Read a recording's channels for replay.

    Parameters
    ----------
    path : str or path-like
        An MCAP file (finished, recovered or truncated).

    Returns
    -------
    Replay

    Raises
    ------
    RecordingError
        The file is missing, is not MCAP, or has no channel.
    """
    path = os.fspath(path)
    _check_path(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    start = end = None
    records, cut = _records(path)
    for record in records:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            start = record.log_time if start is None else min(start, record.log_time)
            end = record.log_time if end is None else max(end, record.log_time)
    if not channels:
        raise RecordingError("no channels to replay", path=path)
    out = {}
    for cid, channel in channels.items():
        schema = schemas.get(channel.schema_id)
        out[cid] = ReplayChannel(
            id=cid, topic=channel.topic, message_encoding=channel.message_encoding,
            metadata=dict(channel.metadata),
            schema_name=schema.name if schema else "",
            schema_encoding=schema.encoding if schema else "",
            schema=bytes(schema.data) if schema else b"",
            messages=counts.get(cid, 0))
    return Replay(path=path, channels=out, start_time=start or 0, end_time=end or 0,
                  truncated=bool(cut))
