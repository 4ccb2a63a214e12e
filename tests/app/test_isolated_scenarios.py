"""The paper scenarios with every component isolated (cosim/isolation/master.py) reach the
goal exactly as in process: identical recordings with the wall clock omitted."""

from __future__ import annotations

from pathlib import Path

import pytest

from walkassist.app import run_scenario, run_walkassist
from walkassist.app.visualisation import walk_assist_logger
from walkassist.cosim.isolation.master import Isolation
from walkassist.cosim.observer.mcap_log import WallClock

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def paper_fmus(tmp_path_factory) -> Path:
    """The project's FMUs: ``build/fmus`` if up to date, else a fresh build."""
    from walkassist.fmu_build.build import ensure_built, is_up_to_date

    names = ("walker", "human_paper", "controller")
    built = REPO / "build" / "fmus"
    if all(is_up_to_date(built / f"{n}.fmu", n) for n in names):
        return built
    out = tmp_path_factory.mktemp("paper_fmus")
    ensure_built(out, list(names))
    return out


@pytest.mark.parametrize("scenario", ["paper-flat-6", "paper-flat-10", "paper-flat-16",
                                      "paper-slope-16"])
def test_paper_scenarios_isolated_give_identical_recordings(scenario, paper_fmus, tmp_path):
    paths, results = {}, {}
    for how, iso in (("in", None), ("out", Isolation(isolate=("all",)))):
        paths[how] = tmp_path / f"{how}.mcap"
        results[how] = run_scenario(scenario, fmu_dir=paper_fmus, isolation=iso, observers=(
            walk_assist_logger(paths[how], wall_clock=WallClock.OMIT),))
    assert results["out"].reached_goal is True
    assert results["out"].goal_error_position == results["in"].goal_error_position
    assert results["out"].n_steps == results["in"].n_steps > 500
    assert paths["in"].read_bytes() == paths["out"].read_bytes()


def test_export_ssp_writes_the_isolation_annotation_that_run_follows(paper_fmus, tmp_path):
    from walkassist.cli import main
    from walkassist.cosim.isolation.master import apply_isolation
    from walkassist.cosim.ssp.reader import read_system
    from walkassist.cosim.ssp.writer import write_ssp

    out = tmp_path / "iso.ssp"
    assert main(["export-ssp", "--scenario", "paper-flat-16", "--fmu-dir", str(paper_fmus),
                 "--isolate", "human", "--step-timeout", "controller=30", str(out)]) == 0
    system = read_system(out)
    flags = {c.name: (c.isolated, c.step_timeout) for c in system.components}
    assert flags == {"walker": (False, None), "human": (True, None),
                     "controller": (True, 30.0)}
    # exported again, it stays; and it is what a run of the archive does
    again = tmp_path / "again.ssp"
    write_ssp(system, again)
    assert {c.name: (c.isolated, c.step_timeout) for c in read_system(again).components} == flags
    assert {c.name: c.isolated for c in apply_isolation(system).components} == {
        "walker": False, "human": True, "controller": True}
    r = run_walkassist(out)
    assert r.reached_goal is True
