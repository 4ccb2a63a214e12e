"""studies/safety.toml: one run per hazard scenario (a ``scenarios`` axis) and the safety
table as its summary (``[summary] columns``). The full study is a command
(``walkassist sweep studies/safety.toml``, docs/safety.md); here two of its rows, cut
short, run on a local cluster of one worker."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from fmu_support import fmu_paths  # noqa: F401  (fixture)
from walkassist.analysis.metrics import format_value, load_walk_assist_run
from walkassist.analysis.safety import SAFETY_METRIC_UNITS, safety_metrics
from walkassist.app.scenarios import SCENARIOS
from walkassist.errors import ConfigurationError
from walkassist.sweep.study import expand_runs, read_study, run_study

REPO = Path(__file__).resolve().parents[2]
HAZARDS = [n for n, sc in SCENARIOS.items() if sc.description.startswith("hazard:")]


@pytest.fixture(scope="module")
def study_file(fmu_paths, tmp_path_factory):  # noqa: F811
    """studies/safety.toml, its FMU folder pointed at the current build."""
    text = (REPO / "studies" / "safety.toml").read_text(encoding="utf-8")
    fmu_dir = fmu_paths["controller"].parent
    assert 'fmu_dir = "../build/fmus"' in text
    path = tmp_path_factory.mktemp("safety") / "safety.toml"
    path.write_text(text.replace('fmu_dir = "../build/fmus"', f'fmu_dir = "{fmu_dir}"'),
                    encoding="utf-8")
    return path


def test_the_study_has_one_run_per_hazard_and_the_safety_columns(study_file):
    study = read_study(study_file)
    runs = expand_runs(study)
    assert [r.scenario for r in runs] == HAZARDS and len(HAZARDS) == 10
    assert [dict(r.labels)["scenario"] for r in runs] == HAZARDS
    assert len({r.name for r in runs}) == len(runs)  # each hazard is a run of its own
    assert study.summary and set(study.summary) <= set(SAFETY_METRIC_UNITS)


def test_two_rows_of_the_study_give_the_safety_table(study_file, tmp_path):
    study = read_study(study_file)
    rows = [dataclasses.replace(r, stop_time=3.5) for r in expand_runs(study)
            if r.scenario in ("let-go-flat", "weak-brakes-downhill")]
    result = run_study(study, tmp_path / "out", workers=1, progress=False, runs=rows)
    assert [r["status"] for r in result.rows] == ["ok", "ok"], result.rows
    lines = Path(result.summary_md).read_text(encoding="utf-8").splitlines()
    head = [c.strip().strip("`") for c in lines[0].strip("|").split("|")]
    assert head == ["scenario", *study.summary]  # no run failed: no error column
    assert len(lines) == 4
    for line, row in zip(lines[2:], result.rows):
        cells = [c.strip() for c in line.strip("|").split("|")]
        expected = safety_metrics(load_walk_assist_run(row["mcap"]))
        assert cells[0] == row["scenario"]
        assert cells[1:] == [format_value(expected[c]) for c in study.summary]
    # the let-go row: found at 3 s, so its measures are numbers (inf: not at rest yet)
    let_go = safety_metrics(load_walk_assist_run(result.rows[0]["mcap"]))
    assert let_go["n_let_go"] == 1 and not math.isnan(let_go["let_go_time_to_rest_max"])
    # a second sweep finds both runs done
    again = run_study(study, tmp_path / "out", workers=1, progress=False, runs=rows)
    assert again.executed == [] and len(again.skipped) == 2
    assert Path(again.summary_md).read_text(encoding="utf-8").splitlines() == lines


def test_a_scenarios_axis_names_shipped_scenarios(tmp_path, fmu_paths):  # noqa: F811
    fmu_dir = fmu_paths["controller"].parent
    path = tmp_path / "bad.toml"
    path.write_text(f'[study]\nfmu_dir = "{fmu_dir}"\n[[axes]]\nscenarios = ["let-go-flat", '
                    '"no-such-hazard"]\n[summary]\ncolumns = "n_let_go"\n', encoding="utf-8")
    with pytest.raises(ConfigurationError) as err:
        read_study(path)
    text = str(err.value)
    assert "unknown scenario 'no-such-hazard'" in text and "[summary]" in text
    path.write_text('[study]\nsystem = "."\n[[axes]]\nscenarios = ["let-go-flat"]\n',
                    encoding="utf-8")
    with pytest.raises(ConfigurationError, match="scenarios axis goes with a scenario"):
        read_study(path)


def test_the_summary_table_shows_a_failed_run_with_its_error():
    from walkassist.sweep.study import summary_table

    rows = [{"scenario": "a", "x": 0.123456, "error": ""},
            {"scenario": "b", "error": "FMUError: boom"}]
    assert summary_table(rows, ["scenario"], ["x"]) == [
        "| scenario | `x` | error |", "|---|---|---|", "| a | 0.1235 |  |",
        "| b | - | FMUError: boom |"]
    assert summary_table(rows[:1], ["scenario"], ["x"])[0] == "| scenario | `x` |"
