"""The checkpoint record of the recording format: encoded and decoded, written as an
MCAP attachment by the chunked writer, found by the reader, kept by ``recover``."""

from __future__ import annotations

import io

import pytest
from mcap.reader import make_reader

from walkassist.errors import RecordingError
from walkassist.recording import format as fmt
from walkassist.recording.reader import (CheckpointRef, checkpoint_times, load_checkpoint,
                                         parse_checkpoint_ref, recorded_messages)
from walkassist.recording.recover import recover
from walkassist.recording.writer import ChunkedWriter


def _checkpoint(t_ns):
    return fmt.Checkpoint(time_ns=t_ns, n_steps=t_ns // 10, fmus={"a": "ab" * 32},
                          states={"a": b"\x00state-a" * 3, "b": b""},
                          master=bytes(range(256)))


def test_a_checkpoint_round_trips():
    cp = _checkpoint(2_000)
    back = fmt.decode_checkpoint(fmt.encode_checkpoint(cp), source="x.mcap")
    assert back == fmt.Checkpoint(**{**cp.__dict__, "source": "x.mcap"})
    with pytest.raises(ValueError, match="not a walkassist checkpoint"):
        fmt.decode_checkpoint(b"garbage")
    with pytest.raises(ValueError, match="cut short"):
        fmt.decode_checkpoint(fmt.encode_checkpoint(cp)[:-300])


def _write(path, *, finish=True):
    f = open(path, "wb")
    w = ChunkedWriter(f)
    w.start()
    schema = w.register_schema("s", "jsonschema", b"{}")
    channel = w.register_channel("/a", "json", schema)
    for t in range(0, 50):
        w.add_message(channel, t * 100, b'{"t":%d}' % t, t * 100)
        if t % 10 == 9:
            w.add_attachment(fmt.CHECKPOINT, fmt.CHECKPOINT_MEDIA_TYPE, t * 100,
                             fmt.encode_checkpoint(_checkpoint(t * 100)))
    if finish:
        w.finish()
    else:
        w.flush()
    f.close()


def test_the_writer_indexes_attachments_and_the_reader_finds_them(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.attachment_count == 5
        assert [m.log_time for _, _, m in reader.iter_messages()] == [t * 100 for t in range(50)]
    assert checkpoint_times(path) == [900, 1900, 2900, 3900, 4900]
    assert load_checkpoint(CheckpointRef(str(path))).time_ns == 4900
    cp = load_checkpoint(CheckpointRef(str(path), 1.9e-6))
    assert cp == fmt.Checkpoint(**{**_checkpoint(1900).__dict__, "source": str(path)})
    assert [m[1] for m in recorded_messages(path, 3)] == [0, 100, 200]
    with open(path, "rb") as f:  # the record walk reads what the mcap reader reads
        expected = [(c.topic, m.log_time, m.data)
                    for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert list(recorded_messages(path, 10 ** 6)) == expected


def test_a_killed_file_is_recovered_first(tmp_path):
    path = tmp_path / "killed.mcap"
    _write(path, finish=False)
    with pytest.raises(RecordingError, match="recover"):
        load_checkpoint(str(path))
    fixed = tmp_path / "fixed.mcap"
    recover(path, fixed)
    assert checkpoint_times(fixed) == [900, 1900, 2900, 3900, 4900]
    assert load_checkpoint(f"{fixed}@0.0000039").states["a"] == b"\x00state-a" * 3


def test_checkpoint_references():
    assert parse_checkpoint_ref("runs/a.mcap@30") == CheckpointRef("runs/a.mcap", 30.0)
    assert parse_checkpoint_ref("runs/a.mcap") == CheckpointRef("runs/a.mcap", None)
    assert str(CheckpointRef("a.mcap", 5.0)) == "a.mcap@5"
    with pytest.raises(RecordingError, match="not a number"):
        parse_checkpoint_ref("a.mcap@soon")
