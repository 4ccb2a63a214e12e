"""recording/recover.py and crash safety of cosim/observer/mcap_log.py (as the application uses it).

A writer process is killed with SIGKILL; the file it leaves must hold every message up
to the last chunk flushed before the kill, and ``walkassist recover`` must turn it into
a complete, indexed file. The end-to-end kill of a real run is in test_mcap_run.py.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from numpy.testing import assert_allclose
from mcap.exceptions import McapError
from mcap.reader import make_reader

from walkassist import cli
from walkassist.app.visualisation import walk_assist_logger
from walkassist.cosim.observer.mcap_log import WallClock
from walkassist.recording.reader import load_run
from walkassist.recording.recover import recover, scan

from crash import kill_after
from mcap_fake_view import FakeView, drive



def _messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        return [(c.topic, m.log_time, m.data)
                for _, c, m in reader.iter_messages(log_time_order=False)]


def _kill_writer(tmp_path, seconds_before_kill, *driver_args):
    """Start the crash driver, wait until it reports ``seconds_before_kill`` flushed
    simulated seconds, SIGKILL it; return (file, last reported time [ns])."""
    out = tmp_path / "killed.mcap"
    printed = kill_after("mcap_fake_view.py", seconds_before_kill, str(out),
                         str(tmp_path / "fmus"), *driver_args)
    return out, printed[-1]


def test_sigkill_loses_nothing_before_the_last_flushed_second(tmp_path):
    broken, last_ns = _kill_writer(tmp_path, 3)
    assert last_ns == 3_000_000_000
    found = scan(broken)
    assert not found.complete and found.chunks >= 3
    # the unfinished file cannot be opened with the indexed reader's summary
    with open(broken, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except McapError:
            summary = None
    assert summary is None
    fixed = tmp_path / "fixed.mcap"
    report = recover(broken, fixed)
    msgs = _messages(fixed)
    assert report.messages == len(msgs)
    for topic in ("/walker", "/human", "/controller"):
        times = [lt for t, lt, _ in msgs if t == topic]
        # every step from 0 to the last reported second, none missing
        expected = list(range(0, last_ns + 1, 10_000_000))
        assert times[:len(expected)] == expected
    # the recovered messages equal those of an undisturbed run of the same input
    ref = tmp_path / "ref.mcap"
    drive(walk_assist_logger(ref, wall_clock=WallClock.OMIT), FakeView(tmp_path / "fmus"),
          last_ns // 10_000_000)
    ref_msgs = [m for m in _messages(ref) if m[1] <= last_ns and m[0] != "/log"]
    got = [m for m in msgs if m[1] <= last_ns and m[0] != "/log"]
    assert Counter(got) == Counter(ref_msgs)
    with open(fixed, "rb") as f:
        recovery = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert recovery["walkassist.recovery"]["complete"] == "false"
    assert "walkassist.provenance" in recovery


def test_sigkill_at_a_long_step_keeps_the_last_closed_chunk(tmp_path):
    """At a 0.1 s step a second's chunk (a few KB) fits in the stream's buffer: it is on
    disk only if the flush reaches the operating system. Killed while waiting right
    after the flush of 3 s, the file holds every step up to 3 s."""
    broken, last_ns = _kill_writer(tmp_path, 3, "100000000", "3000000000")
    assert last_ns == 3_000_000_000
    run = load_run(broken)
    assert run.truncated  # no summary, no footer
    for name in ("walker", "human", "controller"):
        assert_allclose(run.time(name), np.arange(31) * 0.1, atol=1e-9)
    ref = tmp_path / "ref.mcap"
    drive(walk_assist_logger(ref, wall_clock=WallClock.OMIT),
          FakeView(tmp_path / "fmus", step_size_ns=100_000_000), 30)
    recover(broken, tmp_path / "fixed.mcap")
    got = _messages(tmp_path / "fixed.mcap")
    assert Counter(m for m in got if m[0] != "/log") == Counter(
        m for m in _messages(ref) if m[0] != "/log")


def test_every_truncation_point_gives_a_prefix(tmp_path):
    path = tmp_path / "run.mcap"
    drive(walk_assist_logger(path, chunk_period_ns=200_000_000), FakeView(tmp_path / "fmus"), 150)
    full = _messages(path)
    data = path.read_bytes()
    previous = -1
    for cut in range(9, len(data), max(1, len(data) // 97)):
        cut_path = tmp_path / "cut.mcap"
        cut_path.write_bytes(data[:cut])
        fixed = tmp_path / "cut-fixed.mcap"
        report = recover(cut_path, fixed)
        msgs = _messages(fixed)
        assert msgs == full[:len(msgs)]  # a prefix, in order, byte-identical
        assert len(msgs) >= previous  # never fewer for a longer file
        assert not report.complete
        previous = len(msgs)
    assert previous > len(full) * 0.8
    report = recover(path, tmp_path / "whole.mcap")
    assert report.complete and _messages(tmp_path / "whole.mcap") == full


def test_cli_recover(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    drive(walk_assist_logger(path), FakeView(tmp_path / "fmus"), 50)
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(path.read_bytes()[:-500])
    assert cli.main(["recover", str(broken), str(tmp_path / "fixed.mcap")]) == 0
    out = capsys.readouterr().out
    assert "was truncated" in out and "messages" in out
    assert len(_messages(tmp_path / "fixed.mcap")) > 0


def test_cli_recover_rejects_a_non_mcap_file(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    assert cli.main(["recover", str(bad), str(tmp_path / "out.mcap")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err


def test_recover_refuses_to_overwrite_its_input(tmp_path):
    path = tmp_path / "run.mcap"
    drive(walk_assist_logger(path), FakeView(tmp_path / "fmus"), 5)
    with pytest.raises(ValueError):
        recover(path, path)
