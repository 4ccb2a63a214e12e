"""A chunked MCAP writer whose chunks the caller closes: the byte layer of the MCAP logger.

The ``mcap`` package's :class:`mcap.writer.Writer` closes a chunk only by size and
compresses at a fixed zstd level. A crash-safe recording needs chunks closed on the
caller's clock (once per simulated second) and flushed to the operating system at once,
and a lean recording a higher zstd level; a per-step logger also wants a cheap
``add_message``. :class:`ChunkedWriter` does that and nothing else. It writes the same
records as the ``mcap`` writer (from :mod:`mcap.records`): schemas, channels and
messages in zstd chunks (a schema or channel ahead of its first use), each chunk followed by its
message indexes, metadata records, and on :meth:`ChunkedWriter.finish` the data-end
record with the data-section CRC, a summary (schemas, channels, statistics, chunk and
metadata indexes, summary offsets) and the footer.

Lifecycle: ``ChunkedWriter(stream)``, :meth:`~ChunkedWriter.start`, any number of
``register_*`` / :meth:`~ChunkedWriter.add_message` / :meth:`~ChunkedWriter.add_metadata`
/ :meth:`~ChunkedWriter.flush`, then :meth:`~ChunkedWriter.finish` once.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from typing import BinaryIO, Mapping

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd,
                          Footer, Header, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)

__all__ = ["ChunkedWriter", "MAGIC"]

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, times
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_OP_MESSAGE = int(Opcode.MESSAGE)
_NO_TIME = 2 ** 64 - 1  # the start time of a chunk without messages, until one comes


class ChunkedWriter:
    """Writes an MCAP file to ``stream``; chunks close on :meth:`flush` or by size.

    Parameters
    ----------
    stream : binary file object
        Opened for writing; not closed by the writer.
    zstd_level : int, default 1
        Compression level of the chunks (zstd 1..22).
    chunk_size : int, default 4 MiB
        Uncompressed size [bytes] at which a chunk is closed even without :meth:`flush`.
    """

    def __init__(self, stream: BinaryIO, *, zstd_level: int = 1,
                 chunk_size: int = 4 * 1024 * 1024) -> None:
        self._stream = stream
        self._compressor = zstandard.ZstdCompressor(level=zstd_level)
        self._chunk_size = chunk_size
        self._offset = 0
        self._crc = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._n_messages = 0
        self._start_time = 0
        self._end_time = 0
        self._reset_chunk()

    # -- the data section -------------------------------------------------------

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._offset += len(data)

    def _write_record(self, record) -> tuple[int, int]:
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        offset = self._offset
        self._write(data)
        return offset, len(data)

    def start(self, *, profile: str = "", library: str = "") -> None:
        """Write the magic and the header."""
        self._write(MAGIC)
        self._write_record(Header(profile=profile, library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema record to the open chunk; return its id (1, 2, ...)."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._add_to_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None, *,
                         channel_id: int | None = None) -> int:
        """Add a channel record to the open chunk; return its id: ``channel_id`` (a
        caller's own numbering, unique), else 1, 2, ... in order of registration."""
        if channel_id is None:
            channel_id = len(self._channels) + 1
        channel = Channel(id=int(channel_id), topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._add_to_chunk(channel)
        return channel.id

    def _add_to_chunk(self, record) -> None:
        # Schemas and channels go into the open chunk, compressed, ahead of the messages
        # that use them (as the mcap writer does); the summary repeats them.
        builder = RecordBuilder()
        record.write(builder)
        self._chunk += builder.end()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record (outside chunks) and index it."""
        offset, length = self._write_record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def add_attachment(self, name: str, media_type: str, log_time: int, data: bytes) -> None:
        """Close the open chunk, write an attachment record (outside chunks, after the
        messages so far) and index it; flush the stream (times in nanoseconds)."""
        self._close_chunk()
        offset, length = self._write_record(Attachment(
            log_time=int(log_time), create_time=int(log_time), name=name,
            media_type=media_type, data=data))
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=length, log_time=int(log_time),
            create_time=int(log_time), data_size=len(data), name=name,
            media_type=media_type))
        self._stream.flush()

    def add_message(self, channel_id: int, log_time: int, data: bytes,
                    publish_time: int, sequence: int = 0) -> None:
        """Append a message to the open chunk (times in nanoseconds)."""
        self.add_messages(log_time, ((channel_id, data),), publish_time, sequence)

    def add_messages(self, log_time: int, messages, publish_time: int | None = None,
                     sequence: int = 0) -> None:
        """Append messages of one time [ns] to the open chunk.

        ``messages`` is an iterable of ``(channel_id, data)``; ``publish_time``
        defaults to ``log_time``.
        """
        if publish_time is None:
            publish_time = log_time
        buf = self._chunk
        indexes = self._index
        for channel_id, data in messages:
            index = indexes.get(channel_id)
            if index is None:
                index = indexes[channel_id] = []
            index += (log_time, len(buf))  # flat (log_time, offset) pairs
            buf += _MESSAGE_HEAD.pack(_OP_MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                                      sequence, log_time, publish_time)
            buf += data
        if log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        if len(buf) > self._chunk_size:
            self._close_chunk()

    def flush(self) -> None:
        """Close the open chunk (if it holds any record) and flush the stream."""
        self._close_chunk()
        self._stream.flush()

    # -- chunks -----------------------------------------------------------------

    def _reset_chunk(self) -> None:
        self._chunk = bytearray()
        #: channel id -> flat list of the (log_time, offset) pairs of its messages
        self._index: dict[int, list] = {}
        self._chunk_start = _NO_TIME
        self._chunk_end = 0

    def _close_chunk(self) -> None:
        if not self._chunk:
            return
        raw = bytes(self._chunk)
        compressed = self._compressor.compress(raw)
        n_messages = sum(len(pairs) for pairs in self._index.values()) // 2
        if not n_messages:
            self._chunk_start = 0
        else:
            if self._n_messages == 0:
                self._start_time = self._chunk_start
            self._start_time = min(self._start_time, self._chunk_start)
            self._end_time = max(self._end_time, self._chunk_end)
            self._n_messages += n_messages
        chunk = Chunk(compression="zstd", data=compressed,
                      message_start_time=self._chunk_start,
                      message_end_time=self._chunk_end,
                      uncompressed_crc=zlib.crc32(raw), uncompressed_size=len(raw))
        chunk_offset, chunk_length = self._write_record(chunk)
        offsets = {}
        parts = []
        position = self._offset
        for channel_id, pairs in self._index.items():
            self._counts[channel_id] += len(pairs) // 2
            offsets[channel_id] = position
            # the Message Index record: opcode, length, channel id, then the
            # (log_time, offset) array with its byte length
            n_bytes = 8 * len(pairs)
            parts.append(struct.pack(f"<BQHI{len(pairs)}Q", Opcode.MESSAGE_INDEX,
                                     2 + 4 + n_bytes, channel_id, n_bytes, *pairs))
            position += len(parts[-1])
        index_data = b"".join(parts)
        self._write(index_data)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=chunk_offset, chunk_length=chunk_length,
            message_index_offsets=offsets, message_index_length=len(index_data),
            compression="zstd", compressed_size=len(compressed),
            uncompressed_size=len(raw)))
        self._reset_chunk()

    # -- the end ----------------------------------------------------------------

    def finish(self) -> None:
        """Close the last chunk; write data end, summary, footer and magic; flush."""
        self._close_chunk()
        self._write_record(DataEnd(data_section_crc=self._crc))
        summary_start = self._offset
        builder = RecordBuilder()
        groups = []

        def group(opcode, records):
            start = builder.count
            for record in records:
                record.write(builder)
            groups.append(SummaryOffset(group_opcode=opcode,
                                        group_start=summary_start + start,
                                        group_length=builder.count - start))

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._n_messages, schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_time, message_end_time=self._end_time,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        if self._attachment_indexes:
            group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for offset in groups:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     summary_offset_start), crc)
        self._write(summary)
        self._write_record(Footer(summary_start=summary_start,
                                  summary_offset_start=summary_offset_start,
                                  summary_crc=crc))
        self._write(MAGIC)
        self._stream.flush()
