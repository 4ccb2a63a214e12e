"""recording/export.py: ``walkassist export`` of a real run, read back with csv and pyarrow."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import fmu_dir  # noqa: F401 (fixture)
from fmu_support import fmu_paths  # noqa: F401 (fixture)
from needs import require_module
from recordings import rewrite_recording
from walkassist import cli
from walkassist.cosim import run_system
from walkassist.cosim.observer.mcap_log import McapObserver
from walkassist.cosim.ssp.system import Component, System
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


# -- every cell kind, read back by csv, pandas and pyarrow -------------------------------

#: What the FMI 3.0 source C writes at each step from t = 0.01 s (its initial values: 0,
#: False, "x"): a Real, NaN and Inf (recorded as JSON null: non-finite), integers on both
#: sides of 2**53, a Boolean and a String that needs CSV quoting.
CELLS = {"r": ("Float64", 0.0, "V(r) = 0.1 * (t + h);"),
         "nan": ("Float64", 0.0, "V(nan) = NAN;"),
         "inf": ("Float64", 0.0, "V(inf) = -INFINITY;"),
         "i32": ("Int32", 0, "V(i32) = -7;"),
         "big": ("Int64", 0, "V(big) = 9007199254740993LL;"),          # 2**53 + 1
         "low": ("Int64", 0, "V(low) = -9223372036854775807LL - 1;"),  # -2**63
         "ubig": ("UInt64", 0, "V(ubig) = 18446744073709551615ULL;"),  # 2**64 - 1
         "flag": ("Boolean", False, "V(flag) = t > 0.015;"),
         "word": ("String", "x", 'strcpy(V(word), "a,b \\"c\\"");')}
VALUES = {"r": None, "nan": math.nan, "inf": math.nan, "i32": -7, "big": 2**53 + 1,
          "low": -2**63, "ubig": 2**64 - 1, "word": 'a,b "c"'}


@pytest.fixture(scope="module")
def cells(fmu_dir, tmp_path_factory):  # noqa: F811
    """A real run of two FMI 3.0 C FMUs, ``C`` (every cell kind) and ``B`` (y = t + h),
    0.05 s in steps of 0.01 s, and a copy whose ``B`` messages stop after t = 0.02 s (a
    component whose messages stopped: its cells are missing from there)."""
    source = build_fmu(CModel("cells", tuple(
        CVar(n, t, "output", start=s) for n, (t, s, _) in CELLS.items()), fmi_version=3,
        step=" ".join(c for _, _, c in CELLS.values()),
        dependencies={n: [] for n in CELLS}), fmu_dir)
    other = build_fmu(CModel("cells_b", (CVar("y", "Float64", "output", start=0.0),),
                             fmi_version=3, step="V(y) = t + h;", dependencies={"y": []}),
                      fmu_dir)
    folder = tmp_path_factory.mktemp("cells")
    whole, cut = folder / "whole.mcap", folder / "stopped.mcap"
    system = System("cells", "cells", (Component("C", str(source)), Component("B", str(other))),
                    (), stop_time=0.05, step_size=0.01)
    run_system(system, observers=[McapObserver(whole, significant_digits=None)])
    rewrite_recording(whole, cut, lambda topic, t, data:
                      None if topic == "/B" and t > 20_000_000 else data)
    return cut


def _export(cells, tmp_path, *options):
    out = tmp_path / "cells.csv"
    assert cli.main(["export", str(cells), "--csv", str(out),
                     "--parquet", str(tmp_path / "cells.parquet"), *options]) == 0
    return out, tmp_path / "cells.parquet"


def test_every_cell_kind_in_csv_as_the_docs_say(cells, tmp_path):
    out, _ = _export(cells, tmp_path)
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["time"] for r in rows] == [repr(k * 10_000_000 * 1e-9) for k in range(6)]
    recorded = load_run(cells, components=None, required=())["C.r"]
    assert recorded[-1] == pytest.approx(0.005) and len(set(recorded)) == 6
    first, later = rows[0], rows[1:]
    assert [first[f"C.{n}"] for n in CELLS] == ["0.0", "0.0", "0.0", "0", "0", "0", "0",
                                                "0", "x"]
    for i, row in enumerate(later, start=1):
        t = round(float(row["time"]), 2)
        assert float(row["C.r"]) == recorded[i]                  # the exact double
        assert row["C.nan"] == row["C.inf"] == "nan"             # non-finite: nan
        assert row["C.i32"] == "-7"
        assert row["C.big"] == "9007199254740993"               # 2**53 + 1, exact
        assert row["C.low"] == "-9223372036854775808"
        assert row["C.ubig"] == "18446744073709551615"
        assert row["C.flag"] == ("1" if t > 0.025 else "0")  # set by the step from 0.02 s
        assert row["C.word"] == 'a,b "c"'
        # B's messages stopped after 0.02 s: empty cells, not "nan", not 0
        assert row["B.y"] == (repr(float(row["time"])) if t <= 0.02 else ""), (t, row["B.y"])
    assert rows[0]["B.y"] == "0.0"


def test_every_cell_kind_read_by_pandas(cells, tmp_path):
    pd = require_module("pandas", "to read the export back (test extra)")
    out, parquet = _export(cells, tmp_path)
    frame = pd.read_csv(out)
    assert frame["C.big"].dtype == np.int64 and frame["C.big"].iloc[-1] == 2**53 + 1
    assert frame["C.low"].iloc[-1] == -2**63
    assert frame["C.ubig"].dtype == np.uint64 and frame["C.ubig"].iloc[-1] == 2**64 - 1
    assert frame["C.nan"].iloc[1:].isna().all() and frame["C.word"].iloc[-1] == 'a,b "c"'
    assert frame["B.y"].isna().tolist() == [False, False, False, True, True, True]
    table = pd.read_parquet(parquet)
    assert table["C.big"].dtype == np.int64 and table["C.big"].iloc[-1] == 2**53 + 1
    assert table["C.ubig"].dtype == np.uint64 and table["C.ubig"].iloc[-1] == 2**64 - 1
    assert table["C.flag"].dtype == bool and table["C.flag"].tolist() == \
        [False, False, False, True, True, True]
    assert table["B.y"].isna().tolist() == [False, False, False, True, True, True]


def test_every_cell_kind_in_parquet_null_only_where_missing(cells, tmp_path):
    pq = require_module("pyarrow.parquet", "by --parquet (test extra)")
    _, parquet = _export(cells, tmp_path)
    table = pq.read_table(parquet)
    types = {n: str(table.schema.field(f"C.{n}").type) for n in CELLS}
    assert types == {"r": "double", "nan": "double", "inf": "double", "i32": "int64",
                     "big": "int64", "low": "int64", "ubig": "uint64", "flag": "bool",
                     "word": "string"}
    for n in CELLS:  # C has every sample: no nulls, NaN is a value
        assert table.column(f"C.{n}").null_count == 0, n
    nan = table.column("C.nan").to_numpy()
    assert nan[0] == 0.0 and np.isnan(nan[1:]).all()
    assert table.column("C.big").to_pylist()[-1] == 2**53 + 1
    assert table.column("C.low").to_pylist()[-1] == -2**63
    assert table.column("C.ubig").to_pylist()[-1] == 2**64 - 1
    assert table.column("C.word").to_pylist() == ["x"] + ['a,b "c"'] * 5
    y = table.column("B.y")
    assert y.null_count == 3 and y.to_pylist() == [0.0, 0.01, 0.02, None, None, None]
    assert table.column("time").null_count == 0
