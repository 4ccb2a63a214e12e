"""``walkassist recover BROKEN.mcap FIXED.mcap``: rewrite a truncated run with indexes.

A run that was killed leaves an MCAP file without summary, indexes or footer, usually
cut in the middle of a record. :func:`scan` reads such a file record by record, checks
that each record lies wholly inside the file and that each chunk decompresses to its
recorded size and CRC, and stops at the first record that does not. :func:`recover`
writes every schema, channel, message, metadata record and attachment found before that
point into a new, complete file (zstd chunks, indexes, summary), plus a
``walkassist.recovery`` metadata record that says what was lost.
"""

from __future__ import annotations

import argparse
import io
import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Attachment, Channel, Chunk, Footer, Message, Metadata, Schema)
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer

from ..errors import RecordingError
from .format import RECOVERY
from .writer import MAGIC

__all__ = ["ScanResult", "RecoveryReport", "scan", "recover", "add_arguments", "main"]

_MAGIC = MAGIC
_RECORD_HEAD = struct.Struct("<BQ")
_READERS = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata,
            Opcode.ATTACHMENT: Attachment, Opcode.FOOTER: Footer}


@dataclass
class ScanResult:
    """What a linear scan of an MCAP file found.

    Attributes
    ----------
    records : list
        Schema, Channel, Message, Metadata and Attachment records, in file order
        (chunks are broken up into their records).
    chunks : int
        Complete chunks read.
    valid_bytes : int
        Length of the prefix of the file made of whole, valid records [bytes].
    file_bytes : int
        Size of the file [bytes].
    complete : bool
        The file ended with a footer and magic (it was closed cleanly).
    problem : str
        Why the scan stopped early ("" when complete).
    """

    records: list
    chunks: int
    valid_bytes: int
    file_bytes: int
    complete: bool
    problem: str


@dataclass(frozen=True)
class RecoveryReport:
    """Counts of what :func:`recover` wrote.

    Attributes
    ----------
    messages, channels, schemas, metadata, chunks_read : int
    lost_bytes : int
        Bytes of the broken file after the last valid record.
    complete : bool
        The source file was already complete.
    problem : str
    """

    messages: int
    channels: int
    schemas: int
    metadata: int
    chunks_read: int
    lost_bytes: int
    complete: bool
    problem: str


def _parse(opcode: int, body: bytes):
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    if opcode == Opcode.CHUNK:
        return Chunk.read(stream)
    reader = _READERS.get(opcode)
    return None if reader is None else reader.read(stream)


def _iter_file_records(data: bytes, result: ScanResult) -> Iterator:
    offset = len(_MAGIC)
    size = len(data)
    while True:
        result.valid_bytes = offset
        if offset == size:
            result.problem = "the file ends without footer"
            return
        if offset + _RECORD_HEAD.size > size:
            result.problem = f"record header cut at byte {offset}"
            return
        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
        end = offset + _RECORD_HEAD.size + length
        if end > size:
            name = Opcode(opcode).name if opcode in Opcode._value2member_map_ else opcode
            result.problem = f"{name} record at byte {offset} cut after {size - offset} of " \
                             f"{end - offset} bytes"
            return
        body = data[offset + _RECORD_HEAD.size:end]
        try:
            record = _parse(opcode, body)
            if isinstance(record, Chunk):
                inner = breakup_chunk(record, validate_crc=True)
                result.chunks += 1
                yield from inner
            elif isinstance(record, Footer):
                result.valid_bytes = end
                if data[end:end + len(_MAGIC)] == _MAGIC:
                    result.complete = True
                    result.valid_bytes = end + len(_MAGIC)
                    result.problem = ""
                else:
                    result.problem = "footer without closing magic"
                return
            elif record is not None:
                yield record
        except (McapError, ValueError, struct.error, zlib.error, EOFError,
                UnicodeDecodeError) as err:
            result.problem = f"invalid record at byte {offset}: {err}"
            return
        offset = end


def scan(path: str | os.PathLike) -> ScanResult:
    """Read every whole, valid record of an MCAP file, finished or truncated.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    ScanResult

    Raises
    ------
    RecordingError
        When the file cannot be read or does not start with the MCAP magic.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise RecordingError(f"cannot read the recording: {err.strerror}",
                             path=str(path)) from err
    if not data.startswith(_MAGIC):
        raise RecordingError("not an MCAP file (bad magic)", path=str(path))
    result = ScanResult(records=[], chunks=0, valid_bytes=len(_MAGIC),
                        file_bytes=len(data), complete=False, problem="")
    records = result.records
    for record in _iter_file_records(data, result):
        if isinstance(record, (Schema, Channel, Message, Metadata, Attachment)):
            records.append(record)
    return result


def recover(broken: str | os.PathLike, fixed: str | os.PathLike) -> RecoveryReport:
    """Rewrite the readable part of ``broken`` as a complete, indexed MCAP file ``fixed``.

    Schemas and channels keep their ids; messages keep their order, times and data.

    Raises
    ------
    RecordingError
        When ``broken`` is not an MCAP file, or ``fixed`` is ``broken`` or cannot be
        written.
    """
    broken, fixed = Path(broken), Path(fixed)
    if fixed.exists() and broken.exists() and fixed.resolve() == broken.resolve():
        raise RecordingError("the output must not be the input", path=str(fixed))
    found = scan(broken)
    counts = {"messages": 0, "channels": 0, "schemas": 0, "metadata": 0}
    try:
        fixed.parent.mkdir(parents=True, exist_ok=True)
        out = open(fixed, "wb")
    except OSError as err:
        raise RecordingError(f"cannot write the recovered file: {err.strerror}",
                             path=str(fixed)) from err
    with out:
        writer = Writer(out, compression=CompressionType.ZSTD, index_types=IndexType.ALL)
        writer.start(library="walkassist recover")
        schema_ids: dict[int, int] = {0: 0}
        channel_ids: dict[int, int] = {}
        for record in found.records:
            if isinstance(record, Schema):
                if record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(
                        record.name, record.encoding, record.data)
                    counts["schemas"] += 1
            elif isinstance(record, Channel):
                if record.id not in channel_ids:
                    channel_ids[record.id] = writer.register_channel(
                        record.topic, record.message_encoding,
                        schema_ids.get(record.schema_id, 0), dict(record.metadata))
                    counts["channels"] += 1
            elif isinstance(record, Message):
                if record.channel_id in channel_ids:
                    writer.add_message(channel_ids[record.channel_id], record.log_time,
                                       record.data, record.publish_time, record.sequence)
                    counts["messages"] += 1
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
                counts["metadata"] += 1
            elif isinstance(record, Attachment):
                writer.add_attachment(record.create_time, record.log_time, record.name,
                                      record.media_type, record.data)
        lost = found.file_bytes - found.valid_bytes
        writer.add_metadata(RECOVERY, {
            "source": str(broken), "source_bytes": str(found.file_bytes),
            "valid_bytes": str(found.valid_bytes), "lost_bytes": str(lost),
            "chunks_read": str(found.chunks), "messages": str(counts["messages"]),
            "complete": str(found.complete).lower(), "problem": found.problem})
        writer.finish()
    return RecoveryReport(chunks_read=found.chunks, lost_bytes=lost,
                          complete=found.complete, problem=found.problem, **counts)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``walkassist recover``."""
    parser.add_argument("broken", metavar="BROKEN.mcap", help="truncated MCAP file")
    parser.add_argument("fixed", metavar="FIXED.mcap", help="complete MCAP file to write")


def main(args: argparse.Namespace) -> int:
    """Run ``walkassist recover``; print what was kept and lost."""
    report = recover(args.broken, args.fixed)
    state = "was complete" if report.complete else f"was truncated ({report.problem})"
    print(f"{args.broken} {state}: wrote {report.messages} messages on "
          f"{report.channels} channels from {report.chunks_read} chunks to {args.fixed}; "
          f"{report.lost_bytes} bytes lost")
    return 0
