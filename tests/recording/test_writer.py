"""recording/writer.py: ChunkedWriter's records as the MCAP specification lays them out,
read back by the ``mcap`` package and byte by byte (chunks, message indexes, summary)."""

from __future__ import annotations

import json
import struct
import zlib

import pytest
import zstandard
from mcap.opcode import Opcode
from mcap.reader import make_reader

from walkassist.recording.writer import ChunkedWriter

STEP_NS = 10_000_000


def _write(path, *, n_steps=100, flush_every=10, chunk_size=4 * 1024 * 1024):
    """Two channels, /a at every step and /b at every other one; the chunk closed every
    ``flush_every`` steps (0: never, only by size). Returns the messages sent as
    (topic, log_time, data)."""
    sent = []
    with open(path, "wb") as f:
        w = ChunkedWriter(f, chunk_size=chunk_size)
        w.start(profile="", library="walkassist-test")
        schema = w.register_schema("s", "jsonschema", b"{}")
        channels = {"/a": w.register_channel("/a", "json", schema),
                    "/b": w.register_channel("/b", "json", schema)}
        for k in range(n_steps):
            t = k * STEP_NS
            batch = [("/a", json.dumps({"k": k}).encode())]
            if k % 2 == 0:
                batch.append(("/b", json.dumps({"k": k, "pad": "x" * 40}).encode()))
            w.add_messages(t, [(channels[topic], data) for topic, data in batch])
            sent += [(topic, t, data) for topic, data in batch]
            if flush_every and k % flush_every == flush_every - 1:
                w.flush()
        w.finish()
    return sent


def _read(path, **kw):
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data)
                for _, c, m in make_reader(f, validate_crcs=True).iter_messages(**kw)]


def _summary(path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary()


def _chunk_messages(data: bytes, index) -> tuple[bytes, dict[int, tuple]]:
    """The chunk of ``index`` decompressed, and its messages by offset in it:
    offset -> (channel id, log time)."""
    start = index.chunk_start_offset
    assert data[start] == Opcode.CHUNK
    body = data[start + 9:start + index.chunk_length]
    _, _, size, crc = struct.unpack_from("<QQQI", body)
    (n,) = struct.unpack_from("<I", body, 28)
    compression = body[32:32 + n].decode()
    (length,) = struct.unpack_from("<Q", body, 32 + n)
    raw = zstandard.ZstdDecompressor().decompress(body[40 + n:40 + n + length],
                                                  max_output_size=size)
    assert compression == "zstd" and len(raw) == size and zlib.crc32(raw) == crc
    messages, pos = {}, 0
    while pos < len(raw):
        opcode, record_length = struct.unpack_from("<BQ", raw, pos)
        if opcode == Opcode.MESSAGE:
            channel_id, _, log_time = struct.unpack_from("<HIQ", raw, pos + 9)
            messages[pos] = (channel_id, log_time)
        pos += 9 + record_length
    assert pos == len(raw)
    return raw, messages


def test_messages_and_summary_read_back_by_the_mcap_reader(tmp_path):
    path = tmp_path / "w.mcap"
    sent = _write(path)
    assert _read(path) == sent  # CRCs validated
    summary = _summary(path)
    stats = summary.statistics
    assert stats.message_count == len(sent) == 150
    assert stats.channel_message_counts == {1: 100, 2: 50}
    assert (stats.message_start_time, stats.message_end_time) == (0, 99 * STEP_NS)
    assert stats.chunk_count == len(summary.chunk_indexes) == 10


@pytest.mark.parametrize("start, end", [(0, 5 * STEP_NS), (15 * STEP_NS, 42 * STEP_NS),
                                        (95 * STEP_NS, 200 * STEP_NS)])
def test_time_range_reads_find_every_message_in_the_range(tmp_path, start, end):
    # the reader skips chunks by their start and end times
    path = tmp_path / "w.mcap"
    sent = _write(path)
    assert _read(path, starting_at=start, ending_before=end) == [
        m for m in sent if start <= m[1] < end]


def test_chunk_times_and_message_indexes_point_at_their_messages(tmp_path):
    path = tmp_path / "w.mcap"
    _write(path)
    data = path.read_bytes()
    for index in _summary(path).chunk_indexes:
        raw, messages = _chunk_messages(data, index)
        times = [t for _, t in messages.values()]
        assert (index.message_start_time, index.message_end_time) == (min(times), max(times))
        assert index.uncompressed_size == len(raw)
        indexed = {}
        for channel_id, offset in index.message_index_offsets.items():
            opcode, _, cid, n_bytes = struct.unpack_from("<BQHI", data, offset)
            assert opcode == Opcode.MESSAGE_INDEX and cid == channel_id
            pairs = struct.unpack_from(f"<{n_bytes // 8}Q", data, offset + 15)
            for log_time, position in zip(pairs[::2], pairs[1::2]):
                indexed[position] = (channel_id, log_time)
        assert indexed == messages  # every message indexed, at its offset


def test_a_chunk_closes_when_it_outgrows_its_size(tmp_path):
    path = tmp_path / "w.mcap"
    sent = _write(path, flush_every=0, chunk_size=1000)
    assert _read(path) == sent
    indexes = _summary(path).chunk_indexes
    largest_step = 2 * 31 + len(b'{"k": 99}') + len(json.dumps({"k": 98, "pad": "x" * 40}))
    assert len(indexes) >= 4
    for index in indexes[:-1]:
        assert 1000 < index.uncompressed_size <= 1000 + largest_step
