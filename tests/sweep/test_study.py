"""sweep/study.py: study files, their expansion into hashed runs, and sweeps on Dask.

The reading and expansion tests use small files written here (FMU hashes are hashes of
bytes, so any file serves as an FMU that is never run). The sweep tests run the real
FMUs through the real master on a local cluster of 2 workers and on a separately started
``dask scheduler`` + ``dask worker``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from walkassist.recording.reader import load_run
from walkassist.sweep.study import check_runs, expand_runs, file_sha256, read_study, run_study
from walkassist.errors import ConfigurationError

from needs import require_module


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture()
def folder(tmp_path):
    """A study folder with a system folder and two FMU files (bytes only)."""
    (tmp_path / "system").mkdir()
    _write(tmp_path / "system" / "SystemStructure.ssd", "<ssd/>")
    (tmp_path / "fmus").mkdir()
    (tmp_path / "fmus" / "a.fmu").write_bytes(b"fmu a")
    (tmp_path / "fmus" / "b.fmu").write_bytes(b"fmu b")
    return tmp_path


GRID = """
[study]
name = "grid"
system = "system"
fmu_dir = "fmus"
stop_time = 2.5
step_size = 0.01
algorithm = "jacobi"

[parameters]
"walker.slope_type" = 1

[[axes]]
variable = "human.f_m"
range = { start = 6.0, stop = 20.0, num = 3 }

[[axes]]
name = "walker.slope_h"
variables = ["walker.slope_h", "controller.goal_z"]
values = [[0.0, 0.0], [0.2, 0.19]]

[[axes]]
replace = "human"
fmus = ["a.fmu", { fmu = "b.fmu", rename = { "human.f_m" = "human.F_max" }, parameters = { "human.F_start" = 1.0 } }]

[[cases]]
parameters = { "human.f_m" = nan }
"""


def test_read_study_axes_and_defaults(folder):
    study = read_study(_write(folder / "grid.toml", GRID))
    assert study.name == "grid"
    assert study.system == str((folder / "system").resolve())
    assert (study.stop_time, study.step_size, study.algorithm) == (2.5, 0.01, "jacobi")
    f_m, slope, human = study.axes
    assert [v for (v,) in f_m.values] == [6.0, 13.0, 20.0]
    assert slope.variables == ("walker.slope_h", "controller.goal_z")
    assert slope.values == ((0.0, 0.0), (0.2, 0.19))
    assert human.replace == "human"
    assert human.values[0] == (str((folder / "fmus" / "a.fmu").resolve()), (), ())
    assert human.values[1][1:] == ((("human.F_start", 1.0),),
                                   (("human.f_m", "human.F_max"),))
    assert math.isnan(dict(study.cases[0].parameters)["human.f_m"])


def test_expansion_is_the_product_then_the_cases(folder):
    study = read_study(_write(folder / "grid.toml", GRID))
    runs = expand_runs(study)
    assert len(runs) == 3 * 2 * 2 + 1
    assert len({r.name for r in runs}) == len(runs)
    assert [r.index for r in runs] == list(range(len(runs)))
    first = runs[0]
    assert dict(first.labels) == {"human.f_m": 6.0, "walker.slope_h": 0.0,
                                  "replace.human": "a.fmu"}
    assert dict(first.parameters) == {"human.f_m": 6.0, "walker.slope_h": 0.0,
                                      "controller.goal_z": 0.0, "walker.slope_type": 1}
    # the last axis varies fastest; b.fmu renames f_m and brings its own parameter
    second = dict(runs[1].parameters)
    assert second == {"human.F_max": 6.0, "human.F_start": 1.0, "walker.slope_h": 0.0,
                      "controller.goal_z": 0.0, "walker.slope_type": 1}
    assert runs[1].replace[0][0] == "human"
    assert runs[1].replace[0][2] == file_sha256(folder / "fmus" / "b.fmu")
    assert dict(runs[1].labels)["replace.human"] == "b.fmu"
    assert dict(runs[2].labels)["walker.slope_h"] == 0.2
    case = runs[-1]
    assert math.isnan(dict(case.parameters)["human.f_m"]) and case.replace == ()


def test_run_names_hash_the_inputs_and_file_contents(folder):
    path = _write(folder / "grid.toml", GRID)
    names = [r.name for r in expand_runs(read_study(path))]
    assert names == [r.name for r in expand_runs(read_study(path))]  # stable
    # the study's name and the FMU's path are not inputs, the FMU's content is
    moved = folder / "elsewhere"
    moved.mkdir()
    (moved / "b.fmu").write_bytes(b"fmu b")
    (moved / "a.fmu").write_bytes(b"fmu a")
    _write(folder / "renamed.toml", GRID.replace('name = "grid"', 'name = "other"')
           .replace('fmu_dir = "fmus"', 'fmu_dir = "elsewhere"'))
    assert [r.name for r in expand_runs(read_study(folder / "renamed.toml"))] == names
    (folder / "fmus" / "b.fmu").write_bytes(b"fmu b, rebuilt")
    changed = [r.name for r in expand_runs(read_study(path))]
    assert changed[0::2] == names[0::2]  # the a.fmu runs
    assert set(changed[1::2]).isdisjoint(names)  # the b.fmu runs are new runs
    # so is a changed system file, a changed stop time or step
    _write(folder / "system" / "SystemStructure.ssd", "<ssd></ssd>")
    assert set(r.name for r in expand_runs(read_study(path))).isdisjoint(changed)
    for old, new in (("stop_time = 2.5", "stop_time = 3.0"),
                     ("step_size = 0.01", "step_size = 0.02"),
                     ('algorithm = "jacobi"', 'algorithm = "gauss-seidel"')):
        other = _write(folder / "o.toml", GRID.replace(old, new))
        assert expand_runs(read_study(other))[0].name != expand_runs(read_study(path))[0].name


def test_range_by_step_and_seeded_random_samples(folder):
    text = """
[study]
system = "system"
[[axes]]
variable = "walker.slope_h"
range = { start = 0.0, stop = 0.3, step = 0.1 }
[[axes]]
variable = "controller.compute_latency"
random = { samples = 4, seed = SEED, low = 0.0, high = 0.1 }
[[axes]]
variable = "human.f_m"
random = { samples = 3, seed = 1, mean = 10.0, std = 2.0 }
"""
    study = read_study(_write(folder / "r.toml", text.replace("SEED", "7")))
    assert study.name == "r"  # default: the file's stem
    h, latency, f_m = study.axes
    assert [v for (v,) in h.values] == pytest.approx([0.0, 0.1, 0.2, 0.3], abs=1e-12)
    draws = [v for (v,) in latency.values]
    assert len(draws) == 4 and all(0.0 <= d < 0.1 for d in draws) and len(set(draws)) == 4
    again = read_study(_write(folder / "r2.toml", text.replace("SEED", "7")))
    assert [v for (v,) in again.axes[1].values] == draws
    other = read_study(_write(folder / "r3.toml", text.replace("SEED", "8")))
    assert [v for (v,) in other.axes[1].values] != draws
    normal = [v for (v,) in f_m.values]
    assert len(set(normal)) == 3 and all(abs(v - 10.0) < 10.0 for v in normal)
    assert len(expand_runs(study)) == 4 * 4 * 3


def test_joint_random_samples_of_linked_variables(folder):
    text = """
[study]
system = "system"
[[axes]]
variables = ["human.f_m", "walker.slope_h"]
random = { samples = 5, seed = 3, low = [6.0, 0.0], high = [20.0, 0.3] }
[[axes]]
variable = "controller.period"
values = [0.1, 0.2]
"""
    study = read_study(_write(folder / "mc.toml", text))
    axis = study.axes[0]
    assert axis.joint and axis.columns == ("human.f_m", "walker.slope_h")
    assert len(axis.values) == 5
    assert all(6.0 <= f < 20.0 and 0.0 <= h < 0.3 for f, h in axis.values)
    assert len({f for f, _ in axis.values}) == 5 and len({h for _, h in axis.values}) == 5
    runs = expand_runs(study)
    assert len(runs) == 5 * 2  # the samples are points, not crossed with each other
    assert [k for k, _ in runs[0].labels] == ["human.f_m", "walker.slope_h",
                                             "controller.period"]
    assert dict(runs[0].labels)["human.f_m"] == axis.values[0][0]
    again = read_study(_write(folder / "mc2.toml", text))
    assert again.axes[0].values == axis.values
    bad = text.replace("low = [6.0, 0.0]", "low = [6.0]")
    with pytest.raises(ConfigurationError, match="random low must be a list of 2 numbers"):
        read_study(_write(folder / "mc3.toml", bad))


def test_a_bad_study_lists_every_problem(folder):
    text = """
[study]
scenario = "paper-flat-16"
system = "system"
algorithm = "euler"
fmu_dir = "nowhere"
stop_time = -1
colour = "red"
[parameters]
"f_m" = 3
[[axes]]
variable = "human.f_m"
values = []
[[axes]]
replace = "human"
fmus = ["missing.fmu"]
[[axes]]
variables = ["walker.slope_h", "controller.goal_z"]
values = [[0.1]]
[[axes]]
variable = "walker.m"
range = { start = 1, stop = 2 }
"""
    with pytest.raises(ConfigurationError) as info:
        read_study(_write(folder / "bad.toml", text))
    err = info.value
    assert err.path.endswith("bad.toml") and err.exit_status == 2
    text_of = "\n".join(err.problems)
    for needle in ("exactly one of 'scenario' or 'system'", "algorithm must be one of",
                   "stop_time must be a positive number", "unknown key 'colour'",
                   "'f_m' is not of the form comp.var", "'values' must be a non-empty list",
                   "missing.fmu", "does not give one value for each",
                   "range is {start, stop, num}", "FMU folder"):
        assert needle in text_of, needle
    assert len(err.problems) == 10


def test_missing_or_broken_file_is_one_error(folder):
    with pytest.raises(ConfigurationError, match="study file not found"):
        read_study(folder / "nope.toml")
    with pytest.raises(ConfigurationError, match="cannot read study file"):
        read_study(_write(folder / "broken.toml", "[study\nname = 1"))


def test_study_without_axes_is_one_run_and_duplicates_are_one_run(folder):
    study = read_study(_write(folder / "one.toml", '[study]\nsystem = "system"\n'))
    assert len(expand_runs(study)) == 1
    text = '[study]\nsystem = "system"\n[[axes]]\nvariable = "human.f_m"\nvalues = [6, 8, 6]\n'
    study = read_study(_write(folder / "dup.toml", text))
    runs = expand_runs(study)
    assert len(runs) == 3 and runs[0].name == runs[2].name != runs[1].name


# --------------------------------------------------------------------------------------
# Sweeps: the real FMUs through the real master, on Dask
# --------------------------------------------------------------------------------------

REPO = Path(__file__).resolve().parents[2]

SMALL = """
[study]
name = "small"
scenario = "paper-flat-16"
fmu_dir = "{fmu_dir}"
stop_time = 0.6
step_size = 0.02

[[axes]]
variable = "human.f_m"
values = [8.0, 12.0, 16.0]

[[axes]]
replace = "human"
fmus = ["human_paper.fmu",
        {{ fmu = "human_speed.fmu", rename = {{ "human.f_m" = "human.F_max" }}, parameters = {{ "human.F_start" = 6.0 }} }}]

[[cases]]                      # fails on purpose: a NaN user strength
parameters = {{ "human.f_m" = nan }}
"""

#: Columns that hold wall-clock measurements, not results of the model.
_CLOCK_COLUMNS = ("wall_time_s", "cpu_time_s", "mcap", "replan_latency_median",
                  "replan_latency_p95", "replan_latency_max")


@pytest.fixture(scope="module")
def built_fmus(tmp_path_factory) -> Path:
    """A current build of every FMU: ``build/fmus`` if up to date, else a fresh one."""
    from walkassist.fmu_build.build import discover_slaves, ensure_built, is_up_to_date

    names = discover_slaves()
    built = REPO / "build" / "fmus"
    if all(is_up_to_date(built / f"{n}.fmu", n) for n in names):
        return built
    out = tmp_path_factory.mktemp("fmus")
    ensure_built(out, names)
    return out


@pytest.fixture(scope="module")
def small_study(tmp_path_factory, built_fmus) -> Path:
    folder = tmp_path_factory.mktemp("study")
    return _write(folder / "small.toml", SMALL.format(fmu_dir=built_fmus))


@pytest.fixture(scope="module")
def local_sweep(small_study, tmp_path_factory):
    """The small study on a local cluster of 2 workers."""
    from walkassist.sweep.study import run_study

    out = tmp_path_factory.mktemp("local")
    return run_study(read_study(small_study), out, workers=2, progress=False)


def _table(path: Path) -> list[dict[str, str]]:
    import csv

    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_local_sweep_table_and_failure_row(local_sweep, small_study):
    import json

    from walkassist.sweep.summary import read_path

    runs = expand_runs(read_study(small_study))
    assert len(runs) == 7
    assert local_sweep.executed and sorted(local_sweep.executed) == sorted(r.name for r in runs)
    assert local_sweep.skipped == []
    table = _table(Path(local_sweep.results_csv))
    assert [row["run"] for row in table] == [r.name for r in runs]
    assert {"status", "error", "human.f_m", "replace.human", "final_position_error",
            "passive_time_fraction", "energy_injected"} <= set(table[0])

    failed = [row for row in table if row["status"] != "ok"]
    assert len(failed) == 1
    assert failed[0]["run"] == runs[-1].name and failed[0]["human.f_m"] == "nan"
    assert failed[0]["error"] and failed[0]["final_position_error"] == ""

    ok = [row for row in table if row["status"] == "ok"]
    assert len(ok) == 6
    pids = set()
    for row, spec in zip(ok, runs[:-1]):
        assert row["error"] == ""
        f_m = dict(spec.labels)["human.f_m"]
        assert float(row["human.f_m"]) == f_m
        if row["replace.human"] == "human_paper.fmu":
            # F = f_m (1 + 0.2 sin(pi t / 2)) >= f_m on [0, 2 s], equal at t = 0
            assert float(row["F_min"]) == pytest.approx(f_m, abs=1e-9)
        else:
            assert row["replace.human"] == "human_speed.fmu"
            assert float(row["F_max"]) <= f_m + 1e-9  # f_m was renamed to its F_max
            assert float(row["F_min"]) >= 0.0
        # the recording is there and has every step
        xs, _ys = read_path(row["mcap"])
        assert len(xs) == int(float(row["n_steps"])) + 1 == round(0.6 / 0.02) + 1
        record = json.loads(Path(row["mcap"]).with_suffix(".json").read_text())
        assert record["inputs"]["parameters"] == dict(spec.parameters)
        assert record["worker"]["OPENBLAS_NUM_THREADS"] == "1"
        # the command's numerics profile reached the worker processes, in time
        assert record["worker"]["numerics"].startswith("portable: OpenBLAS ")
        assert "not as asked" not in record["worker"]["numerics"]
        pids.add(record["worker"]["pid"])
    assert len(pids) == 2  # both worker processes ran runs
    # different users give different results
    assert len({row["final_x"] for row in ok}) > 1


def test_parquet_table_matches_the_csv(local_sweep):
    pq = require_module("pyarrow.parquet", "to write results.parquet: pip's test extra")
    assert local_sweep.results_parquet is not None
    rows = pq.read_table(local_sweep.results_parquet).to_pylist()
    table = _table(Path(local_sweep.results_csv))
    assert [r["run"] for r in rows] == [r["run"] for r in table]
    assert [r["status"] for r in rows] == [r["status"] for r in table]
    for row, csv_row in zip(rows, table):
        assert row["error"] == csv_row["error"]
        assert row["human.f_m"] == pytest.approx(float(csv_row["human.f_m"]), nan_ok=True)
        if row["status"] == "ok":
            assert row["final_x"] == float(csv_row["final_x"])
        else:
            assert row["final_x"] is None


def test_second_invocation_runs_nothing_new(local_sweep, small_study):
    from walkassist.sweep.study import run_study

    out = Path(local_sweep.out_dir)
    before = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    table = (out / "results.csv").read_text()
    again = run_study(read_study(small_study), out, workers=2, progress=False)
    assert again.executed == []
    assert sorted(again.skipped) == sorted(r["run"] for r in local_sweep.rows)
    assert again.cluster_time == 0.0  # not even a cluster was started
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()} == before
    assert (out / "results.csv").read_text() == table
    assert [r["status"] for r in again.rows] == [r["status"] for r in local_sweep.rows]


def test_sweep_command_through_a_separate_scheduler_and_worker(local_sweep, small_study,
                                                               tmp_path):
    import json
    import os
    import subprocess
    import sys
    import time

    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    scheduler_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(
            [str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--scheduler-file", str(scheduler_file)],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            assert procs[0].poll() is None, "dask scheduler exited"
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(
            [str(bin_dir / "dask"), "worker", address, "--nworkers", "2", "--nthreads", "1",
             "--host", "127.0.0.1", "--no-dashboard"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "remote"
        done = subprocess.run(
            [str(bin_dir / "walkassist"), "sweep", str(small_study), "--out", str(out),
             "--scheduler", address], env=env, capture_output=True, text=True, timeout=300)
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in reversed(procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
    assert done.returncode == 0, done.stderr
    assert "7 runs (7 executed, 0 already done), 6 ok, 1 failed" in done.stdout
    assert "7/7 done, 1 failed" in done.stderr
    local = _table(Path(local_sweep.results_csv))
    remote = _table(out / "results.csv")
    assert [r["run"] for r in remote] == [r["run"] for r in local]
    for a, b in zip(local, remote):
        for key in a:
            if key in _CLOCK_COLUMNS:
                continue
            try:
                assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-9, abs=1e-12,
                                                      nan_ok=True), key
            except ValueError:
                assert b[key] == a[key], key


def test_sweep_command_lists_and_retries_failed_runs(local_sweep, small_study, capsys):
    from walkassist import cli

    assert cli.main(["sweep", str(small_study), "--list"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in listed] == [r["run"] for r in local_sweep.rows]
    out = Path(local_sweep.out_dir)
    failed = next(r["run"] for r in local_sweep.rows if r["status"] != "ok")
    stamp = (out / "runs" / f"{failed}.json").stat().st_mtime_ns
    assert cli.main(["sweep", str(small_study), "--out", str(out), "--workers", "1",
                     "--retry-failed"]) == 0
    captured = capsys.readouterr()
    assert "7 runs (1 executed, 6 already done), 6 ok, 1 failed" in captured.out
    assert (out / "runs" / f"{failed}.json").stat().st_mtime_ns > stamp


def test_sweep_command_bad_study_is_one_line(tmp_path, capsys):
    from walkassist import cli

    bad = _write(tmp_path / "bad.toml", '[study]\nscenario = "x"\nalgorithm = "euler"\n'
                                        f'fmu_dir = "{tmp_path}"\n')
    assert cli.main(["sweep", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("walkassist sweep: error: ") and "algorithm must be one of" in err
    assert "Traceback" not in err


def test_unknown_components_and_variables_are_found_before_any_run(built_fmus, tmp_path,
                                                                    capsys):
    from walkassist import cli

    text = SMALL.format(fmu_dir=built_fmus) + """
[[cases]]
parameters = { "human.fm" = 3.0, "wheel.m" = 1.0, "controller.goal_x" = 5.0 }
replace = { human = "human_speed.fmu" }
"""
    study = _write(tmp_path / "typo.toml", text)
    assert cli.main(["sweep", str(study), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "the study sets variables its FMUs do not have" in err
    assert "human.fm: human_speed.fmu has no variable 'fm'" in err
    assert "wheel.m: no component 'wheel' in the system" in err
    assert "goal_x" not in err and "F_max" not in err  # those exist
    assert not (tmp_path / "out" / "results.csv").exists()  # nothing ran


def test_the_example_study_is_valid(built_fmus, tmp_path):
    from walkassist.sweep.study import check_runs

    text = (REPO / "studies" / "slope-force.toml").read_text()
    assert 'fmu_dir = "../build/fmus"' in text
    study = read_study(_write(tmp_path / "slope-force.toml",
                              text.replace('"../build/fmus"', f'"{built_fmus}"')))
    runs = expand_runs(study)
    check_runs(study, runs)  # every variable exists in the FMUs it is set on
    assert len(runs) == 8 * 4 * 2 == len({r.name for r in runs})
    labels = [dict(r.labels) for r in runs]
    assert sorted({l["human.f_m"] for l in labels}) == pytest.approx(
        [6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0])
    assert sorted({l["walker.slope_h"] for l in labels}) == [0.0, 0.1, 0.2, 0.3]
    assert {l["replace.human"] for l in labels} == {"human_paper.fmu", "human_speed.fmu"}
    # the controller's goal height follows the slope: z(6 m) = h / (1 + e^-6)
    for r in runs:
        p = dict(r.parameters)
        h, e = p["walker.slope_h"], math.exp(-6.0)
        assert p["controller.goal_z"] == pytest.approx(h / (1.0 + e), abs=1e-9)
        assert p["controller.goal_alpha"] == pytest.approx(
            math.atan(h * 2.0 * e / (1.0 + e) ** 2), abs=1e-9)


def test_a_run_that_kills_its_worker_is_a_row_and_is_tried_again(built_fmus, tmp_path):
    from cfmu import CModel, CVar, build_fmu  # tests/cosim/conftest.py puts it on the path

    from walkassist.sweep.study import run_study

    crash = build_fmu(CModel("crash_human", (
        CVar("f_m", causality="parameter", start=10.0, unit="N"),
        CVar("F", causality="output", start=10.0, unit="N"),
    ), init="V(F) = V(f_m);", step="V(F) = V(f_m); if (t >= 0.1) abort();",
        dependencies={"F": []}), tmp_path)
    study = read_study(_write(tmp_path / "crash.toml", f"""
[study]
scenario = "paper-flat-16"
fmu_dir = "{built_fmus}"
stop_time = 0.3
step_size = 0.05
in_process = ["human"]         # not isolated: the crash takes the Dask worker down
[[axes]]
replace = "human"
fmus = ["human_paper.fmu", "{crash}"]
"""))
    good, bad = (r.name for r in expand_runs(study))
    first = run_study(study, tmp_path / "out", workers=2, progress=False)
    rows = {r["run"]: r for r in first.rows}
    assert rows[good]["status"] == "ok"
    assert rows[bad]["status"] == "failed" and "KilledWorker" in rows[bad]["error"]
    assert rows[bad]["replace.human"] == Path(crash).name
    runs_dir = tmp_path / "out" / "runs"
    assert (runs_dir / f"{good}.json").exists() and not (runs_dir / f"{bad}.json").exists()
    again = run_study(study, tmp_path / "out", workers=1, progress=False)
    assert again.executed == [bad] and again.skipped == [good]


def test_an_isolated_fmu_that_segfaults_is_a_failed_row_and_the_worker_survives(
        built_fmus, tmp_path):
    from cfmu import build_fmu, with_fault
    from mcap_cfmus import human_model

    from walkassist.recording.reader import load_run
    from walkassist.sweep.study import run_study

    crash = build_fmu(with_fault(human_model(), "segfault", 0.1), tmp_path)
    study = read_study(_write(tmp_path / "segv.toml", f"""
[study]
scenario = "paper-flat-16"
fmu_dir = "{built_fmus}"
stop_time = 0.3
step_size = 0.05
step_timeout = 60              # a replaced FMU is isolated anyway; this keeps the others too
[[axes]]
replace = "human"
fmus = ["human_paper.fmu", "{crash}", "human_speed.fmu"]
"""))
    assert study.isolation.step_timeout == 60
    good, bad, speed = (r.name for r in expand_runs(study))
    result = run_study(study, tmp_path / "out", workers=2, progress=False)
    rows = {r["run"]: r for r in result.rows}
    assert rows[good]["status"] == rows[speed]["status"] == "ok"
    assert rows[bad]["status"] == "failed"
    assert rows[bad]["error"] == ("ComponentCrashError: human: fmi2DoStep crashed the worker "
                                  "process (SIGSEGV: Segmentation fault) at t = 0.10 s")
    assert "KilledWorker" not in json.dumps(result.rows)
    # the run's recording is closed and holds the steps before the fault
    run = load_run(rows[bad]["mcap"])
    assert not run.truncated and run.components["walker"].time[-1] == pytest.approx(0.1)


def test_a_study_of_an_ssp_archive(built_fmus, tmp_path):
    from walkassist.app.scenarios import load_scenario
    from walkassist.sweep.study import run_study
    from walkassist.cosim.ssp.writer import write_ssp

    ssp = write_ssp(load_scenario("paper-flat-10", fmu_dir=built_fmus), tmp_path / "p.ssp",
                    name="paper-flat-10")
    study = read_study(_write(tmp_path / "ssp.toml", """
[study]
system = "p.ssp"
stop_time = 0.3
step_size = 0.05
[[axes]]
variable = "human.f_m"
values = [7.0, 11.0]
"""))
    assert study.system == str(Path(ssp).resolve()) and study.scenario is None
    result = run_study(study, tmp_path / "out", workers=1, progress=False)
    assert [r["status"] for r in result.rows] == ["ok", "ok"]
    # F = f_m (1 + 0.2 sin(pi t / 2)) is f_m at t = 0: the values reached the archive's FMU
    assert [r["F_min"] for r in result.rows] == pytest.approx([7.0, 11.0], abs=1e-9)
    assert result.rows[0]["n_steps"] == 6


def test_a_study_axis_over_a_delay_gives_one_row_per_value(built_fmus, tmp_path):
    study = read_study(_write(tmp_path / "lag.toml", f"""
[study]
scenario = "paper-flat-10"
fmu_dir = "{built_fmus}"
stop_time = 0.5
[[manipulator]]
name = "sensor"
target = "controller.F"
type = "delay"
delay = 0.0
[[axes]]
manipulator = "sensor.delay"
values = [0.0, 0.05, 0.1]
"""))
    runs = expand_runs(study)
    assert [dict(r.labels)["sensor.delay"] for r in runs] == [0.0, 0.05, 0.1]
    assert len({r.name for r in runs}) == 3
    result = run_study(study, tmp_path / "out", workers=1, progress=False)
    rows = result.rows
    assert [r["status"] for r in rows] == ["ok"] * 3
    assert [r["sensor.delay"] for r in rows] == [0.0, 0.05, 0.1]
    for row, n in zip(rows, (0, 5, 10)):  # the delay in steps of 0.01 s reached the run
        run = load_run(row["mcap"])
        human, sensed = run["human.F"], run["controller.F"]
        assert (sensed[n:] == human[:len(human) - n]).all()
        if n:
            assert not (sensed == human).all()
    # a setting no manipulator has is found before anything runs
    bad = read_study(_write(tmp_path / "bad.toml", f"""
[study]
scenario = "paper-flat-10"
fmu_dir = "{built_fmus}"
[[axes]]
manipulator = "sensor.delay"
values = [0.1]
"""))
    with pytest.raises(ConfigurationError, match="no manipulator 'sensor'"):
        check_runs(bad, expand_runs(bad))


def test_the_force_sensor_study_is_valid(built_fmus, tmp_path):
    text = (REPO / "studies" / "force-sensor.toml").read_text()
    study = read_study(_write(tmp_path / "force-sensor.toml",
                              text.replace('"../build/fmus"', f'"{built_fmus}"')))
    runs = expand_runs(study)
    check_runs(study, runs)
    assert len(runs) == 7 * 4 == len({r.name for r in runs})
    delays = sorted({dict(r.labels)["force-sensor.delay"] for r in runs})
    assert delays[0] == 0.0 and delays[-1] == 0.3
