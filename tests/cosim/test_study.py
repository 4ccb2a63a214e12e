"""cosim/study.py: study files, their expansion into hashed runs, and sweeps on Dask.

The reading and expansion tests use small files written here (FMU hashes are hashes of
bytes, so any file serves as an FMU that is never run). The sweep tests run the real
FMUs through the real master on a local cluster of 2 workers and on a separately started
``dask scheduler`` + ``dask worker``.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from walkassist.cosim.study import expand_runs, file_sha256, read_study
from walkassist.errors import ConfigurationError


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
