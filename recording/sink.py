"""Message sinks: where a logger's channels, messages and metadata go.

A :class:`MessageSink` receives exactly what a recording holds, in the order a logger
produces it: channels (:class:`.format.Channel`, each with an id the logger chooses:
1, 2, ... in order of declaration), metadata records, and batches of messages of one
simulation time. :class:`McapSink` writes them to an MCAP file (the recording); a live
view (e.g. a Foxglove WebSocket server) implements the same five methods and gets the
same channels and messages.

Lifecycle, in this order: ``add_channel`` / ``add_metadata`` / ``add_messages`` /
``flush`` any number of times (a channel before its first message), then ``close``
once; ``close`` again is a no-op. The calls come from the master's thread, once per
communication step: a sink keeps them cheap, and one that can fail without harm to the
run (a viewer that went away) does not raise, since an exception ends the run.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Protocol, Sequence

from ..errors import RecordingError
from .format import MESSAGE_ENCODING, PROFILE, SCHEMA_ENCODING, Channel
from .writer import ChunkedWriter

__all__ = ["MessageSink", "McapSink"]


class MessageSink(Protocol):
    """What a logger writes to (see the module docstring for the lifecycle)."""

    def add_channel(self, channel_id: int, channel: Channel) -> None:
        """Declare ``channel`` under ``channel_id`` (1, 2, ...), before its messages."""

    def add_metadata(self, name: str, record: Mapping[str, str]) -> None:
        """A metadata record (e.g. :data:`.format.PROVENANCE`)."""

    def add_messages(self, time_ns: int, messages: Sequence[tuple[int, bytes]]) -> None:
        """Messages ``(channel_id, data)`` of simulation time ``time_ns`` [ns]
        (non-decreasing from call to call); ``data`` is JSON text."""

    def flush(self) -> None:
        """Everything so far should reach its reader now (a chunk boundary)."""

    def close(self) -> None:
        """The end: no more calls follow. Safe to call more than once."""


class McapSink:
    """A :class:`MessageSink` that writes an MCAP file (:class:`.writer.ChunkedWriter`).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mcap`` file; its folder is created if missing; an existing file is
        replaced.
    library : str, default ""
        The header's ``library`` field (e.g. ``"walkassist/0.1.0"``).
    zstd_level : int, default 1
        Compression level of the chunks (1..22).
    chunk_size : int, default 4 MiB
        Uncompressed size [bytes] that closes a chunk even without :meth:`flush`.

    Raises
    ------
    RecordingError
        The zstd level is out of range, or the file cannot be created.
    """

    def __init__(self, path: str | os.PathLike, *, library: str = "", zstd_level: int = 1,
                 chunk_size: int = 4 * 1024 * 1024) -> None:
        if not 1 <= int(zstd_level) <= 22:
            raise RecordingError(f"zstd level {zstd_level} is not in 1..22", path=str(path))
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as err:
            raise RecordingError(f"cannot create the recording: {err.strerror}",
                                 path=str(path)) from err
        self._writer = ChunkedWriter(self._file, zstd_level=int(zstd_level),
                                     chunk_size=chunk_size)
        self._writer.start(profile=PROFILE, library=library)
        #: the writer's own method: no call in between on the per-step path
        self.add_messages = self._writer.add_messages
        self._schema_ids: dict[str, int] = {}
        self._closed = False

    def add_channel(self, channel_id: int, channel: Channel) -> None:
        w = self._writer
        schema_id = self._schema_ids.get(channel.schema_name)
        if schema_id is None:
            schema_id = self._schema_ids[channel.schema_name] = w.register_schema(
                channel.schema_name, SCHEMA_ENCODING, channel.schema)
        w.register_channel(channel.topic, MESSAGE_ENCODING, schema_id, channel.metadata,
                           channel_id=channel_id)

    def add_metadata(self, name: str, record: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, record)

    def add_messages(self, time_ns: int, messages: Sequence[tuple[int, bytes]]) -> None:
        self._writer.add_messages(time_ns, messages)

    def add_attachment(self, name: str, media_type: str, time_ns: int, data: bytes) -> None:
        """Write an attachment (a checkpoint) after the messages so far, on disk at once
        (only the file has them: not part of :class:`MessageSink`)."""
        self._writer.add_attachment(name, media_type, time_ns, data)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the operating system."""
        self._writer.flush()

    def close(self) -> None:
        """Finish the file (indexes, summary, footer) and close it. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()
