"""Checkpoints, resumed runs and branches through the real FMUs, the real master and
the MCAP files (``walkassist run --checkpoint-every``, ``--resume``; issue 23)."""

from __future__ import annotations

import hashlib
import math

import pytest
from mcap.reader import make_reader

from walkassist import cli
from walkassist.app import run_scenario
from walkassist.app.visualisation import walk_assist_logger
from walkassist.cosim.isolation.master import Isolation
from walkassist.cosim.observer.mcap_log import WallClock
from walkassist.errors import ConfigurationError, RecordingError
from walkassist.recording import format as fmt
from walkassist.recording.reader import checkpoint_times, load_checkpoint, recorded_messages
from walkassist.recording.recover import recover

from crash import kill_after
from fmu_support import fmu_paths  # noqa: F401  (fixture)

WALL_CLOCK = {"controller.solve_time"}


@pytest.fixture(scope="module")
def fmu_dir(fmu_paths):  # noqa: F811
    return str(fmu_paths["walker"].parent)


def _messages(path):
    return list(recorded_messages(path, 10 ** 9))


def _digest(messages):
    h = hashlib.sha256()
    for topic, log_time, data in messages:
        h.update(topic.encode() + b"\0" + str(log_time).encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def _run(fmu_dir, out, **kw):
    return run_scenario("paper-flat-16", fmu_dir=fmu_dir,
                        observers=[walk_assist_logger(out, wall_clock=WallClock.OMIT)], **kw)


def _same_end_state(a, b):
    assert a.final.keys() == b.final.keys()
    for key, value in a.final.items():
        if key in WALL_CLOCK:
            continue
        other = b.final[key]
        if isinstance(value, float):
            assert other == pytest.approx(value, rel=1e-12, abs=1e-12), key
        else:
            assert other == value, key


@pytest.fixture(scope="module")
def reference(fmu_dir, tmp_path_factory):
    """The uninterrupted run with a checkpoint every second (and its result)."""
    out = tmp_path_factory.mktemp("ref") / "ref.mcap"
    return out, _run(fmu_dir, out, checkpoint_every=1.0)


def test_checkpoints_are_attachments_at_every_second(reference):
    path, result = reference
    times = checkpoint_times(path)
    assert times == [k * 1_000_000_000 for k in range(1, math.ceil(result.end_time))]
    with open(path, "rb") as f:
        reader = make_reader(f)
        names = {a.name for a in reader.iter_attachments()}
        assert names == {fmt.CHECKPOINT}
    cp = load_checkpoint(f"{path}@5")
    assert cp.time_ns == 5_000_000_000 and cp.n_steps == 500
    assert set(cp.states) == {"walker", "human", "controller"}
    assert all(len(s) > 0 for s in cp.states.values())


def test_checkpoints_do_not_change_the_messages(reference, fmu_dir, tmp_path):
    path, result = reference
    plain = tmp_path / "plain.mcap"
    plain_result = _run(fmu_dir, plain)
    assert _digest(_messages(plain)) == _digest(_messages(path))
    _same_end_state(result, plain_result)


def test_resume_at_5s_writes_the_messages_of_the_uninterrupted_run(reference, fmu_dir,
                                                                  tmp_path):
    path, _ = reference
    out = tmp_path / "resumed.mcap"
    # the recorded command line is not a CLI one here: give the scenario again
    status = cli.main(["run", "--scenario", "paper-flat-16", "--fmu-dir", fmu_dir,
                       "--resume", f"{path}@5.0", "--log-wall-clock", "omit", "-o", str(out),
                       "--no-progress"])
    assert status == 0
    ref, resumed = _messages(path), _messages(out)
    after = [m for m in ref if m[1] > 5_000_000_000]
    assert len(after) > 1000
    assert _digest([m for m in resumed if m[1] > 5_000_000_000]) == _digest(after)
    assert _digest(resumed) == _digest(ref)  # the first 5 s copied


def test_resume_from_the_cli_takes_the_recorded_command_line(fmu_dir, tmp_path, capsys):
    first = tmp_path / "first.mcap"
    assert cli.main(["run", "--scenario", "paper-flat-16", "--fmu-dir", fmu_dir,
                     "--checkpoint-every", "2", "--log-wall-clock", "omit", "-o", str(first),
                     "--no-progress"]) == 0
    assert checkpoint_times(first) == [2e9, 4e9, 6e9, 8e9]
    capsys.readouterr()
    assert cli.main(["run", "--resume", str(first), "--json"]) == 0
    summary = capsys.readouterr().out
    resumed = tmp_path / "first-resumed.mcap"
    assert f'"recording": "{resumed}"' in summary and '"resumed_from"' in summary
    assert _digest(_messages(resumed)) == _digest(_messages(first))


def test_killed_run_recovered_and_resumed_ends_in_the_same_state(reference, fmu_dir,
                                                                 tmp_path):
    broken = tmp_path / "killed.mcap"
    printed = kill_after("checkpoint_driver.py", 6, str(broken), fmu_dir)
    assert printed[-1] == 6_000_000_000
    fixed = tmp_path / "fixed.mcap"
    recover(broken, fixed)
    assert checkpoint_times(fixed)[-1] == 6_000_000_000
    out = tmp_path / "resumed.mcap"
    result = _run(fmu_dir, out, resume=str(fixed), checkpoint_every=1.0)
    ref_path, ref_result = reference
    _same_end_state(ref_result, result)
    assert result.stop_reason == ref_result.stop_reason
    assert result.mode_time == ref_result.mode_time
    assert _digest(_messages(out)) == _digest(_messages(ref_path))


def test_a_solve_in_progress_continues_exactly(fmu_dir, tmp_path):
    """A small evaluation budget: a re-plan runs out of it and its solve is continued
    by the next one; a checkpoint taken in between carries the solve."""
    params = {"controller.evaluation_budget": 3}
    ref = tmp_path / "budget.mcap"
    ref_result = _run(fmu_dir, ref, parameters=params, checkpoint_every=0.01, record=True)
    overruns = ref_result.recording.signal("controller.overrun_count")
    times = ref_result.recording.time
    first = next(i for i, n in enumerate(overruns) if n > 0)
    t_ns = round(times[first] * 1e9)  # the step in which the solve ran out ended here
    out = tmp_path / "resumed.mcap"
    result = _run(fmu_dir, out, parameters=params, resume=f"{ref}@{t_ns * 1e-9:.2f}")
    _same_end_state(ref_result, result)
    assert result.final["controller.overrun_count"] == overruns[-1] > 0
    assert _digest(_messages(out)) == _digest(_messages(ref))


def test_resume_isolated_gives_the_same_messages(reference, fmu_dir, tmp_path):
    path, ref_result = reference
    out = tmp_path / "isolated.mcap"
    result = _run(fmu_dir, out, resume=f"{path}@3", checkpoint_every=1.0,
                  isolation=Isolation(isolate=("all",)))
    _same_end_state(ref_result, result)
    assert _digest(_messages(out)) == _digest(_messages(path))
    # the checkpoints the isolated run took (serialised in the workers) are the same
    # states: resuming from one of them gives the same run again
    again = tmp_path / "again.mcap"
    _run(fmu_dir, again, resume=f"{out}@7")
    assert _digest(_messages(again)) == _digest(_messages(path))


def test_resume_errors_name_the_problem(reference, fmu_dir, tmp_path):
    path, _ = reference
    with pytest.raises(RecordingError, match=r"no checkpoint at t = 5.5 s; there are 9 at"):
        load_checkpoint(f"{path}@5.5")
    plain = tmp_path / "plain.mcap"
    _run(fmu_dir, plain, stop_time=1.0)
    with pytest.raises(RecordingError, match="holds no checkpoint"):
        load_checkpoint(str(plain))
    with pytest.raises(ConfigurationError, match="human: not the FMU the checkpoint"):
        _run(fmu_dir, tmp_path / "x.mcap", resume=f"{path}@2",
             replacements={"human": str(fmu_paths_human_speed(fmu_dir))})


def fmu_paths_human_speed(fmu_dir):
    from pathlib import Path
    return Path(fmu_dir) / "human_speed.fmu"
