"""recording/export.py: ``walkassist export`` of a real run, read back with csv and pyarrow."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from fmu_support import fmu_paths  # noqa: F401 (fixture)
from needs import require_module
from walkassist import cli
from walkassist.recording.export import load_all_components, run_table, units_path
from walkassist.recording.reader import load_run


@pytest.fixture(scope="module")
def flat10(fmu_paths, tmp_path_factory):  # noqa: F811
    """``paper-flat-10`` recorded by ``walkassist run`` (every double exact)."""
    out = tmp_path_factory.mktemp("export") / "flat10.mcap"
    fmu_dir = next(iter(fmu_paths.values())).parent
    assert cli.main(["run", "--scenario", "paper-flat-10", "--fmu-dir", str(fmu_dir),
                     "-o", str(out), "--log-digits", "exact", "--no-progress"]) == 0
    return out


def _same(cell: str, expected: float) -> bool:
    value = float(cell)
    return (math.isnan(value) and math.isnan(expected)) or value == expected


def test_csv_read_back_equals_the_recording(flat10, tmp_path, capsys):
    out = tmp_path / "flat10.csv"
    assert cli.main(["export", str(flat10), "--csv", str(out)]) == 0
    assert capsys.readouterr().out.split() == [str(out), str(units_path(out))]
    run = load_run(flat10)
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    expected = ["time"] + [f"{c}.{v}" for c, s in run.components.items() for v in s.signals]
    assert header == expected
    assert {"walker", "human", "controller"} <= set(run.components)
    time = run.time("walker")
    assert len(body) == time.size > 900
    for j, name in enumerate(header):
        values = time if name == "time" else run[name]
        column = [row[j] for row in body]
        bad = [i for i, (cell, v) in enumerate(zip(column, values)) if not _same(cell, v)]
        assert not bad, f"{name}: rows {bad[:5]} differ"
    # integers are written as integers (fmpy's habit), Reals as exact doubles
    mode = header.index("controller.mode")
    assert all(row[mode].lstrip("-").isdigit() for row in body)
    assert body[-1][header.index("walker.y")] == repr(float(run["walker.y"][-1]))
    with open(units_path(out), newline="") as f:
        units = {row["column"]: row for row in csv.DictReader(f)}
    assert list(units) == header
    assert units["time"]["unit"] == "s"
    assert units["walker.v"]["unit"] == run.unit("walker.v") == "m/s"
    assert units["walker.F"]["causality"] == "input"
    assert all(units[n]["unit"] == (run.unit(n) or "") for n in header[1:])


def test_topic_selects_a_component(flat10, tmp_path):
    out = tmp_path / "walker.csv"
    assert cli.main(["export", str(flat10), "--topic", "/walker", "--csv", str(out)]) == 0
    with open(out, newline="") as f:
        header = next(csv.reader(f))
    assert header[0] == "time" and len(header) > 10
    assert all(name.startswith("walker.") for name in header[1:])


def test_parquet_keeps_values_types_and_units(flat10, tmp_path):
    pq = require_module("pyarrow.parquet", "by --parquet (test extra)")
    out = tmp_path / "flat10.parquet"
    assert cli.main(["export", str(flat10), "--parquet", str(out)]) == 0
    table = pq.read_table(out)
    run = load_run(flat10)
    assert table.column_names[0] == "time"
    np.testing.assert_array_equal(table.column("time").to_numpy(), run.time("walker"))
    np.testing.assert_array_equal(table.column("walker.x").to_numpy(), run["walker.x"])
    assert str(table.schema.field("controller.mode").type) == "int64"
    np.testing.assert_array_equal(table.column("controller.mode").to_numpy(),
                                  run["controller.mode"].astype(np.int64))
    assert table.schema.field("walker.v").metadata[b"unit"] == b"m/s"


def test_components_without_samples_at_a_time_are_empty(flat10):
    run = load_all_components(flat10)
    short = type(run.components["human"])(
        name="human", time=run.time("human")[:10], meta=run.components["human"].meta,
        signals={k: v[:10] for k, v in run.components["human"].signals.items()})
    cut = type(run)(path=run.path, components={**run.components, "human": short},
                    metadata=run.metadata)
    table = run_table(cut)
    column = table.columns[table.names.index("human.F")]
    assert len(table) == run.time("walker").size
    assert column.present[:10].all() and not column.present[10:].any()


@pytest.mark.parametrize("make, message", [
    (lambda p: p.write_text("time,x\n0,1\n"), "not an MCAP file"),
    (lambda p: None, "no such file"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, make, message):
    path = tmp_path / "run.mcap"
    make(path)
    assert cli.main(["export", str(path), "--csv", str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and err.startswith("walkassist export")
    assert not (tmp_path / "out.csv").exists()


def test_unknown_topic_exits_2_naming_the_topics(flat10, tmp_path, capsys):
    assert cli.main(["export", str(flat10), "--topic", "/walkr",
                     "--csv", str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown topic /walkr" in err and "/walker" in err
    assert cli.main(["export", str(flat10)]) == 2
    assert "--csv" in capsys.readouterr().err
