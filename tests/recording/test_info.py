"""recording/info.py: ``walkassist info`` of real runs that ended each way."""

from __future__ import annotations

import csv
import json
import re

import pytest

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import fmu_dir, linear_fmus  # noqa: F401 (fixtures)
from fmu_support import fmu_paths  # noqa: F401 (fixture)
from recordings import rewrite_recording
from walkassist import cli
from walkassist.cosim.ssp.system import Component, Connection, System, VariableId
from walkassist.cosim.ssp.writer import write_ssd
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
    assert "ended:      before the stop time: the system's stop signal" in text
    assert f"t = 0 .. {end:g} s" in text
    for name in ("walker", "human", "controller"):
        series = run.components[name]
        n = len(series.signals)
        assert f"{n} variable{'' if n == 1 else 's'}, {len(series)} samples" in text
    assert "human_paper, FMI 2.0, 1 variable, " in text  # not "1 variables"
    assert "master:     gauss-seidel, step 0.01 s, stop time 40 s" in text
    assert "command:    walkassist run --scenario paper-flat-10 --fmu-dir" in text
    info = run_info(runs["early"])
    assert info.ending is Ending.STOPPED_EARLY and info.stop_time == pytest.approx(40.0)
    assert info.stop_reason == "stop_signal"
    assert info.end_time == end < 39 and info.finished_file
    assert info.components["controller"]["fmi_version"] == "2.0"


def test_info_json_of_a_run_to_its_stop_time(runs, capsys):
    assert cli.main(["info", str(runs["stop_time"]), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["ending"] == "stop_time" and record["end_time"] == pytest.approx(0.5)
    assert record["stop_reason"] == "stop_time"
    assert record["components"]["walker"]["n_samples"] == 51
    assert record["provenance"]["algorithm"] == "gauss-seidel"


def _as_earlier_version(path, out):
    """``path`` as files of earlier versions end: a bare ``simulation ended``."""
    return rewrite_recording(path, out, lambda topic, t, data: re.sub(
        rb"simulation ended \(\w+\)", b"simulation ended", data))


@pytest.mark.parametrize("kind, ending", [("early", Ending.STOPPED_EARLY),
                                          ("stop_time", Ending.STOP_TIME)])
def test_info_of_a_file_that_did_not_record_its_stop_reason(runs, tmp_path, kind, ending):
    # files of earlier versions end with a bare "simulation ended": the ending is then
    # inferred from the last sample and the recorded stop time
    old = _as_earlier_version(runs[kind], tmp_path / "old.mcap")
    assert b"simulation ended (" not in old.read_bytes()
    info = run_info(old)
    assert info.ending is ending and info.stop_reason is None
    assert info.end_time == run_info(runs[kind]).end_time
    assert info.end_message == "simulation ended"


def test_info_of_a_cut_recording(runs, tmp_path, capsys):
    data = runs["early"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    info = run_info(cut)
    assert info.ending is Ending.UNFINISHED and not info.finished_file
    assert 0 < info.end_time < run_info(runs["early"]).end_time
    assert cli.main(["info", str(cut)]) == 0
    assert "unfinished" in capsys.readouterr().out


def test_info_of_a_recording_cut_anywhere(runs, tmp_path):
    """Wherever the cut falls (in a chunk, a message index, a fixed-size field), the
    file reads up to the cut: unfinished, or how the run ended once the master's last
    log line is before the cut."""
    data = runs["early"].read_bytes()
    whole = run_info(runs["early"])
    cut = tmp_path / "cut.mcap"
    endings = set()
    for share in range(30, 100, 3):  # past the first chunk of component messages
        cut.write_bytes(data[: len(data) * share // 100])
        info = run_info(cut)
        assert not info.finished_file, share
        assert info.ending in (Ending.UNFINISHED, whole.ending), share
        endings.add(info.ending)
    assert endings == {Ending.UNFINISHED, whole.ending}


def test_not_an_mcap_exits_2(tmp_path, capsys):
    path = tmp_path / "notes.mcap"
    path.write_text("hello")
    assert cli.main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an MCAP file" in err


def test_info_and_export_of_a_failed_run_of_another_system(tmp_path, capsys, fmu_dir,
                                                           linear_fmus):  # noqa: F811
    # two C FMUs, no walker: A's output turns NaN at t = 0.3 s, the master fails the run
    nan = build_fmu(CModel("nan_source", (CVar("y", causality="output", start=0.0),),
                           step="V(y) = (t >= 0.3 - 1e-9) ? NAN : 1.0;",
                           dependencies={"y": []}), fmu_dir)
    system = System("broken", "broken", (Component("A", str(nan)),
                                         Component("B", str(linear_fmus[0]))),
                    (Connection(VariableId("A", "y"), VariableId("B", "u")),),
                    stop_time=1.0, step_size=0.1)
    ssd = tmp_path / "SystemStructure.ssd"
    write_ssd(system, ssd)
    out = tmp_path / "failed.mcap"
    assert cli.main(["run", str(ssd), "-o", str(out), "--no-progress"]) == 1
    capsys.readouterr()
    info = run_info(out)
    assert info.ending is Ending.FAILED and set(info.components) == {"A", "B"}
    assert "non-finite value nan on connection A.y -> B.u" in info.end_message
    assert cli.main(["info", str(out)]) == 0
    assert "ended:      FAILED: " in capsys.readouterr().out
    table = tmp_path / "failed.csv"
    assert cli.main(["export", str(out), "--csv", str(table)]) == 0
    with open(table, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "time" and "A.y" in rows[0] and "B.u" in rows[0]
    assert [float(r[0]) for r in rows[1:]] == pytest.approx([0.0, 0.1, 0.2, 0.3])
