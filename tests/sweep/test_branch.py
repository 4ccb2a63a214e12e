"""Branched studies (``from = "RUN.mcap@T"``, issue 23): every variant starts from a
checkpoint of a base run; its messages after T equal those of the same variant run from
the start. Through the real FMUs, the real master, Dask and the MCAP files."""

from __future__ import annotations

import json

import pytest

from walkassist.app import run_scenario
from walkassist.app.visualisation import walk_assist_logger
from walkassist.cosim.observer.mcap_log import WallClock
from walkassist.errors import ConfigurationError
from walkassist.recording.reader import recorded_messages
from walkassist.sweep.study import expand_runs, read_study, run_study

from fmu_support import fmu_paths  # noqa: F401  (fixture)

T_NS = 4_000_000_000


@pytest.fixture(scope="module")
def base(fmu_paths, tmp_path_factory):  # noqa: F811
    """paper-flat-16 with a checkpoint every second: the run the studies branch from."""
    folder = tmp_path_factory.mktemp("base")
    fmu_dir = str(fmu_paths["walker"].parent)
    run_scenario("paper-flat-16", fmu_dir=fmu_dir, checkpoint_every=1.0,
                 observers=[walk_assist_logger(folder / "base.mcap",
                                               wall_clock=WallClock.OMIT)])
    return folder, fmu_dir


def _study(folder, fmu_dir, *, branch, axis='variable = "human.f_m"\nvalues = [16.0]',
           name="s"):
    """A study of two variants that override the user's push from 4 s on."""
    text = f"""
[study]
name = "{name}"
scenario = "paper-flat-16"
fmu_dir = "{fmu_dir}"
{'from = "base.mcap@4"' if branch else ''}

[[manipulator]]
name = "push"
type = "override"
target = "human.F"
value = 12.0
start = 4.0

[[axes]]
manipulator = "push.value"
values = [10.0, 22.0]

[[axes]]
{axis}
"""
    path = folder / f"{name}.toml"
    path.write_text(text)
    return read_study(path)


def _messages(path, after_ns=-1):
    """The messages after ``after_ns``, the controller's wall-clock solve time taken out
    (a study records the wall clock)."""
    out = []
    for topic, log_time, data in recorded_messages(path, 10 ** 9):
        if log_time <= after_ns:
            continue
        if topic == "/controller":
            record = json.loads(data)
            record.pop("solve_time", None)
            data = json.dumps(record).encode()
        out.append((topic, log_time, data))
    return out


def test_branched_variants_continue_as_their_unbranched_runs(base, tmp_path):
    folder, fmu_dir = base
    branched = _study(folder, fmu_dir, branch=True, name="branched")
    plain = _study(folder, fmu_dir, branch=False, name="plain")
    b_specs, p_specs = expand_runs(branched), expand_runs(plain)
    assert {s.name for s in b_specs}.isdisjoint(s.name for s in p_specs)
    b = run_study(branched, tmp_path / "b", workers=1, progress=False, runs=b_specs)
    p = run_study(plain, tmp_path / "p", workers=1, progress=False, runs=p_specs)
    assert [r["status"] for r in b.rows + p.rows] == ["ok"] * 4, b.rows + p.rows
    base_before = _messages(folder / "base.mcap")
    base_before = [m for m in base_before if m[1] < T_NS]
    finals = set()
    for rb, rp in zip(b.rows, p.rows):
        assert rb["push.value"] == rp["push.value"]
        after_b, after_p = _messages(rb["mcap"], T_NS), _messages(rp["mcap"], T_NS)
        assert len(after_b) > 500
        assert after_b == after_p
        # the branch's recording starts with the base run's first 4 s (at 4 s it logs
        # its own manipulator's start)
        assert [m for m in _messages(rb["mcap"]) if m[1] < T_NS] == base_before
        assert rb["final_position_error"] == rp["final_position_error"]
        finals.add(rb["final_position_error"])
    assert len(finals) == 2  # the variants differ


def test_a_branch_refuses_what_it_cannot_change(base, tmp_path):
    folder, fmu_dir = base
    study = _study(folder, fmu_dir, branch=True, name="fixed",
                   axis='variable = "walker.m"\nvalues = [30.0]')
    result = run_study(study, tmp_path / "f", workers=1, progress=False)
    assert [r["status"] for r in result.rows] == ["failed", "failed"]
    assert all("walker.m: a fixed parameter cannot change at a branch" in r["error"]
               for r in result.rows)
    (folder / "late.toml").write_text(
        f'[study]\nscenario = "paper-flat-16"\nfmu_dir = "{fmu_dir}"\n'
        'from = "base.mcap@4.5"\n')
    with pytest.raises(ConfigurationError) as err:
        read_study(folder / "late.toml")
    assert any("no checkpoint at t = 4.5 s" in p for p in err.value.problems)
