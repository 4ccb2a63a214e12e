"""Recordings of cosim/observer/mcap_log.py read by @mcap/core, the TypeScript reader Foxglove
uses (installed from npm by the test), indexed and streaming, with CRCs checked: of the
walk-assist application's logger (with the walker's topics) and of a system of C FMUs
that has no walker, whose recording holds only its own channels."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from mcap.reader import make_reader
from numpy.testing import assert_allclose

from walkassist.app.visualisation import walk_assist_logger
from walkassist.cosim import run_system
from walkassist.cosim.observer.mcap_log import McapObserver
from walkassist.recording.reader import load_run

import mcap_cfmus

import mcap_npm
from mcap_checks import python_view
from mcap_fake_view import FakeView, drive


@pytest.fixture(scope="module")
def npm():
    return mcap_npm.install()


def test_indexed_and_streaming_reads_agree_with_python(npm, tmp_path):
    path = tmp_path / "run.mcap"
    drive(walk_assist_logger(path), FakeView(tmp_path / "fmus"), 300)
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


@pytest.mark.parametrize("logger", ["generic", "walk-assist"])
def test_a_system_without_walker_holds_only_its_own_channels(npm, tmp_path, logger):
    # the walk-assist application attaches its walker extension to every run: on a
    # system without its components it declares nothing
    path = tmp_path / "oscillator.mcap"
    system = mcap_cfmus.oscillator_system(tmp_path / "fmus", stop_time=2.0)
    observer = (McapObserver(path) if logger == "generic" else walk_assist_logger(path))
    result = run_system(system, observers=(observer,))
    assert result.n_steps == 200
    read = json.loads(mcap_npm.node("read_mcap.js", str(path)))
    for mode in ("indexed", "streaming"):
        topics = read[mode]["topics"]
        assert set(topics) == {"/plant", "/law", "/log"}, mode
        assert topics["/plant"]["count"] == topics["/law"]["count"] == 201
        assert topics["/plant"] == python_view(path)["/plant"]
        assert sorted(read[mode]["metadata"]) == ["walkassist.components",
                                                 "walkassist.parameters",
                                                 "walkassist.provenance"]
    assert read["indexed"]["schemas"] == {"/plant": "walkassist.plant",
                                          "/law": "walkassist.law", "/log": "foxglove.Log"}
    # and the recording reads back, values and declarations, through the reader
    run = load_run(path, components=None, required=())
    assert list(run.components) == ["plant", "law"]
    assert run.unit("plant.x") == "m" and run.parameter("plant.k") == 10.0
    saturated = run["law.saturated"] == 1.0  # |u| > 3 N: clipped to 3 N
    assert saturated[1] and not saturated.all()
    assert_allclose(np.abs(run["law.u"][saturated]), 3.0, rtol=0, atol=0)
    assert_allclose(run["plant.E"][1:], 0.5 * 2.0 * run["plant.v"][1:] ** 2
                    + 0.5 * 10.0 * run["plant.x"][1:] ** 2, rtol=1e-10)
    assert {v["name"] for v in run.declared("law")} == {"kp", "kd", "r", "x", "v", "u",
                                                        "saturated"}
