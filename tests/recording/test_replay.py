"""recording/replay.py: a recording's channels and messages as written, for replay."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader

from live_support import paper_fmu_dir, paper_recording  # noqa: F401 (fixtures)
from walkassist.errors import RecordingError
from walkassist.recording.replay import open_replay


def test_channels_schemas_counts_and_bytes_as_the_mcap_reader_has_them(paper_recording):
    replay = open_replay(paper_recording)
    with open(paper_recording, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        expected = [(c.id, m.log_time, m.data) for _, c, m in reader.iter_messages()]
    counts = summary.statistics.channel_message_counts
    assert {c.topic for c in replay.channels.values()} == {
        c.topic for c in summary.channels.values()}
    for cid, channel in replay.channels.items():
        assert channel.messages == counts[cid]
        schema = summary.schemas[summary.channels[cid].schema_id]
        assert (channel.schema_name, channel.schema_encoding, channel.schema) == (
            schema.name, schema.encoding, schema.data)
    got = [(m.channel_id, m.log_time, m.data) for m in replay.messages()]
    assert got == expected
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
    assert replay.start_time == got[0][1] and replay.end_time == got[-1][1]
    assert not replay.truncated
    assert replay.channels[next(c.id for c in replay.channels.values()
                                if c.topic == "/scene")].messages == 1


def test_a_cut_recording_replays_up_to_the_cut(paper_recording, tmp_path):
    data = paper_recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) * 3 // 5])
    full = sum(1 for _ in open_replay(paper_recording).messages())
    replay = open_replay(cut)
    n = sum(1 for _ in replay.messages())
    assert replay.truncated and 0 < n < full


def test_not_a_recording(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        open_replay(bad)
    with pytest.raises(RecordingError, match="no such file"):
        open_replay(tmp_path / "missing.mcap")
