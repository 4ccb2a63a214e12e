"""Recordings of cosim/mcap_log.py read by @mcap/core, the TypeScript reader Foxglove
uses (installed from npm by the test), indexed and streaming, with CRCs checked."""

from __future__ import annotations

import json
import struct

import pytest
from mcap.reader import make_reader

from walkassist.cosim.mcap_log import McapObserver

import mcap_npm
from mcap_checks import python_view
from mcap_fake_view import FakeView, drive


@pytest.fixture(scope="module")
def npm():
    return mcap_npm.install()


def test_indexed_and_streaming_reads_agree_with_python(npm, tmp_path):
    path = tmp_path / "run.mcap"
    drive(McapObserver(path), FakeView(tmp_path / "fmus"), 300)
    result = json.loads(mcap_npm.node("read_mcap.js", str(path)))
    expected = python_view(path)
    for mode in ("indexed", "streaming"):
        topics = result[mode]["topics"]
        assert set(topics) == set(expected), mode
        for topic, stats in expected.items():
            assert topics[topic] == stats, (mode, topic)
        assert sorted(result[mode]["metadata"]) == ["walkassist.components",
                                                   "walkassist.parameters",
                                                   "walkassist.provenance"]
    assert result["streaming"]["done"] is True
    indexed = result["indexed"]
    assert indexed["statistics"]["messageCount"] == indexed["messages"]
    assert indexed["chunks"] == indexed["statistics"]["chunkCount"] >= 3
    assert indexed["schemas"]["/walker"] == "walkassist.walker"
    assert indexed["schemas"]["/tf"] == "foxglove.FrameTransform"


def test_streaming_reader_reads_a_truncated_file(npm, tmp_path):
    path = tmp_path / "run.mcap"
    drive(McapObserver(path), FakeView(tmp_path / "fmus"), 300)
    data = path.read_bytes()
    # the footer (29 bytes before the closing magic) says where the summary starts
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: summary_start * 2 // 3])  # two thirds into the data section
    result = json.loads(mcap_npm.node("read_mcap.js", str(cut), "--stream-only"))
    stream = result["streaming"]
    assert stream["done"] is False and stream["bytesRemaining"] > 0
    walker = stream["topics"]["/walker"]
    assert 0 < walker["count"] < 301
    # every step up to the last complete chunk, each component alike
    assert int(walker["last"]) == (walker["count"] - 1) * 10_000_000
    assert stream["topics"]["/human"]["count"] == walker["count"]


@pytest.mark.parametrize("mode", ["--stream-only", "--indexed-only"])
def test_corrupted_chunk_fails_the_crc_check(npm, tmp_path, mode):
    path = tmp_path / "run.mcap"
    drive(McapObserver(path), FakeView(tmp_path / "fmus"), 150)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    # the chunk's data no longer matches its CRC: flip a bit of the stored CRC (the
    # record: opcode, length, start and end time, size, then the CRC); the data still
    # decompresses, so only the CRC check can find it
    offset = chunk.chunk_start_offset + 1 + 8 + 8 + 8 + 8
    (crc,) = struct.unpack_from("<I", data, offset)
    struct.pack_into("<I", data, offset, crc ^ 1)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(AssertionError, match=f"Incorrect chunk CRC {crc} \\(expected {crc ^ 1}\\)"):
        mcap_npm.node("read_mcap.js", str(bad), mode)
