"""sweep/summary.py: the summary figures of a real (small) study.

(Named ``test_study_summary.py``: ``tests/cosim/test_study.py`` has the basename
``test_study`` and the tests are not packages.)
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from walkassist.sweep.summary import SUMMARY_METRICS, analyze_study, read_path, read_results
from walkassist.errors import ConfigurationError, RecordingError

REPO = Path(__file__).resolve().parents[2]

STUDY = """
[study]
name = "summary"
scenario = "paper-flat-16"
fmu_dir = "{fmu_dir}"
stop_time = 0.5
step_size = 0.05

[[axes]]
variable = "human.f_m"
values = [10.0, 16.0]

[[cases]]
parameters = {{ "human.f_m" = nan }}
"""


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory) -> Path:
    """A swept study of 3 runs (one failing) on a local cluster of 1 worker."""
    from walkassist.sweep.study import read_study, run_study
    from walkassist.fmu_build.build import discover_slaves, ensure_built, is_up_to_date

    names = discover_slaves()
    fmu_dir = REPO / "build" / "fmus"
    if not all(is_up_to_date(fmu_dir / f"{n}.fmu", n) for n in names):
        fmu_dir = tmp_path_factory.mktemp("fmus")
        ensure_built(fmu_dir, names)
    folder = tmp_path_factory.mktemp("summary")
    path = folder / "summary.toml"
    path.write_text(STUDY.format(fmu_dir=fmu_dir), encoding="utf-8")
    run_study(read_study(path), folder / "out", workers=1, progress=False)
    return folder / "out"


def test_read_results_finds_the_axes(study_dir):
    table = read_results(study_dir)
    assert table.axes == ("human.f_m",)
    assert [r["status"] for r in table.rows] == ["ok", "ok", "failed"]
    assert [r["human.f_m"] for r in table.ok()] == [10.0, 16.0]


def test_figures_and_summary(study_dir, tmp_path):
    import matplotlib.image

    written = analyze_study(study_dir, out=tmp_path)
    names = [p.name for p in written]
    assert names == [f"{m}.png" for m, _ in SUMMARY_METRICS] + ["paths.png", "summary.md"]
    for p in written[:-1]:
        image = matplotlib.image.imread(p)
        assert image.shape[0] > 200 and image.shape[1] > 200
        assert image[..., :3].std() > 0.01  # not a blank canvas

    with open(study_dir / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    summary = (tmp_path / "summary.md").read_text()
    assert "3 runs: 2 ok, 1 failed." in summary
    failed = rows[2]
    error = failed["error"].replace("|", "\\|")
    assert error and f"| {failed['run']} | nan | {error} |" in summary
    for row in rows[:2]:  # one run per axis value: the mean is the run's own value
        means = [f"{float(row[m]):.4g}" for m, _ in SUMMARY_METRICS]
        assert f"| {float(row['human.f_m'])} | 1 | " + " | ".join(means) + " |" in summary


def test_paths_come_from_the_recordings(study_dir):
    table = read_results(study_dir)
    for row in table.ok():
        xs, ys = read_path(row["mcap"])
        assert len(xs) == len(ys) == int(row["n_steps"]) + 1
        assert xs[-1] == pytest.approx(row["final_x"], abs=1e-12)
        assert ys[-1] == pytest.approx(row["final_y"], abs=1e-12)


def test_bad_input(tmp_path, capsys):
    from walkassist import cli

    with pytest.raises(ConfigurationError, match="no results.csv"):
        read_results(tmp_path)
    assert cli.main(["analyze-study", str(tmp_path)]) == 2
    assert "not a study folder" in capsys.readouterr().err
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(RecordingError):
        read_path(tmp_path / "x.mcap")
    with pytest.raises(RecordingError, match="not found"):
        read_path(tmp_path / "missing.mcap")
