"""recording/info.py: ``walkassist info`` of real runs that ended each way."""

from __future__ import annotations

import json

import pytest

from fmu_support import fmu_paths  # noqa: F401 (fixture)
from walkassist import cli
from walkassist.recording.info import Ending, run_info
from walkassist.recording.reader import load_run


def _run(fmu_paths, out, *extra):  # noqa: F811
    fmu_dir = next(iter(fmu_paths.values())).parent
    assert cli.main(["run", "--scenario", "paper-flat-10", "--fmu-dir", str(fmu_dir),
                     "-o", str(out), "--no-progress", *extra]) == 0
    return out


@pytest.fixture(scope="module")
def runs(fmu_paths, tmp_path_factory):  # noqa: F811
    folder = tmp_path_factory.mktemp("info")
    return {"early": _run(fmu_paths, folder / "early.mcap"),
            "stop_time": _run(fmu_paths, folder / "short.mcap", "--stop-time", "0.5")}


def test_info_of_a_run_stopped_by_its_signal(runs, capsys):
    assert cli.main(["info", str(runs["early"])]) == 0
    text = capsys.readouterr().out
    run = load_run(runs["early"])
    end = float(run.time("walker")[-1])
    assert "scenario:   paper-flat-10" in text
    assert "before the stop time" in text and f"t = 0 .. {end:g} s" in text
    for name in ("walker", "human", "controller"):
        series = run.components[name]
        assert f"{len(series.signals)} variables, {len(series)} samples" in text
    assert "master:     gauss-seidel, step 0.01 s, stop time 40 s" in text
    info = run_info(runs["early"])
    assert info.ending is Ending.STOPPED_EARLY and info.stop_time == pytest.approx(40.0)
    assert info.end_time == end < 39 and info.finished_file
    assert info.components["controller"]["fmi_version"] == "2.0"


def test_info_json_of_a_run_to_its_stop_time(runs, capsys):
    assert cli.main(["info", str(runs["stop_time"]), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["ending"] == "stop_time" and record["end_time"] == pytest.approx(0.5)
    assert record["components"]["walker"]["n_samples"] == 51
    assert record["provenance"]["algorithm"] == "gauss-seidel"


def test_info_of_a_cut_recording(runs, tmp_path, capsys):
    data = runs["early"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    info = run_info(cut)
    assert info.ending is Ending.UNFINISHED and not info.finished_file
    assert 0 < info.end_time < run_info(runs["early"]).end_time
    assert cli.main(["info", str(cut)]) == 0
    assert "unfinished" in capsys.readouterr().out


def test_not_an_mcap_exits_2(tmp_path, capsys):
    path = tmp_path / "notes.mcap"
    path.write_text("hello")
    assert cli.main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an MCAP file" in err
