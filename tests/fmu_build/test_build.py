"""The build: one FMU per slave module, valid, complete, reproducible, self-contained."""

from __future__ import annotations

from fmu_support import fmu_paths, fmu_run  # noqa: F401  (fixtures)

import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from walkassist.errors import ModelBuildError

from needs import missing
from walkassist.fmu_build import build
from walkassist.fmu_build.slaves.base import (SlaveBase, VarType, input_, output,
                                              parameter)

REPO = Path(__file__).resolve().parents[2]


def test_every_slave_module_becomes_an_fmu(fmu_paths):
    names = build.discover_slaves()
    assert {"walker", "human_paper", "human_speed"} <= set(names)
    assert "base" not in names
    for name in names:
        md = read_model_description(str(fmu_paths[name]))
        assert md.coSimulation.modelIdentifier == name


def test_validate_fmu_reports_no_problem(fmu_paths):
    for name, path in fmu_paths.items():
        assert validate_fmu(str(path)) == [], name


def test_validate_fmu_on_build_fmus():
    """The files `make fmus` wrote (make test builds them first)."""
    fmus = sorted((REPO / "build" / "fmus").glob("*.fmu"))
    if not fmus:
        missing("the FMUs of build/fmus (run `make fmus`)")
    for path in fmus:
        assert validate_fmu(str(path)) == [], path.name


def test_variables_match_the_architecture(fmu_paths):
    md = read_model_description(str(fmu_paths["walker"]))
    v = {x.name: x for x in md.modelVariables}
    for name in ("m", "I11", "I22", "I33", "I13", "r", "b", "g", "tau_max", "slope_type",
                 "slope_h", "slope_k", "slope_y0", "slope_table", "x_start", "y_start",
                 "theta_start", "v_start", "omega_start"):
        assert v[name].causality == "parameter", name
    for name in ("F", "K_r", "K_l"):
        assert v[name].causality == "input" and float(v[name].start) == 0.0
    for name in ("x", "y", "z", "theta", "v", "omega", "alpha", "wheel_speed_r",
                 "wheel_speed_l", "tau_r", "tau_l", "F_g", "P_brake", "E_dissipated",
                 "E_injected"):
        assert v[name].causality == "output", name
    assert v["slope_type"].type == "Integer" and v["slope_table"].type == "String"
    assert float(v["m"].start) == 25.0 and v["m"].unit == "kg"
    assert v["K_r"].unit == "N.m.s/rad" and v["tau_r"].unit == "N.m"
    assert all(x.description for x in md.modelVariables)
    units = {u.name for u in md.unitDefinitions}
    assert {x.unit for x in md.modelVariables if x.unit} <= units
    human = read_model_description(str(fmu_paths["human_speed"]))
    hv = {x.name: x for x in human.modelVariables}
    assert hv["F"].causality == "output" and hv["v"].causality == "input"
    paper = read_model_description(str(fmu_paths["human_paper"]))
    assert {x.name for x in paper.modelVariables if x.causality == "parameter"} == {
        "f_m", "ripple", "frequency"}


def test_model_structure_lists_real_dependencies(fmu_paths):
    md = read_model_description(str(fmu_paths["walker"]))
    outputs = {u.variable.name: u for u in md.outputs}
    assert set(outputs) == {x.name for x in md.modelVariables if x.causality == "output"}
    deps = {name: sorted(d.name for d in u.dependencies) for name, u in outputs.items()}
    assert deps["tau_r"] == ["K_r"] and deps["tau_l"] == ["K_l"]
    assert deps["P_brake"] == ["K_l", "K_r"]
    for name in ("x", "y", "theta", "v", "omega", "E_dissipated"):
        assert deps[name] == [], name  # the state does not feed through
    initial = {u.variable.name for u in md.initialUnknowns}
    assert initial == set(outputs)
    human = read_model_description(str(fmu_paths["human_speed"]))
    assert all(u.dependencies == [] for u in human.outputs)  # F is a state: no loop


def test_build_is_reproducible(tmp_path):
    a = build.build_fmu("walker", tmp_path / "a").path.read_bytes()
    b = build.build_fmu("walker", tmp_path / "b").path.read_bytes()
    assert a == b
    with zipfile.ZipFile(tmp_path / "a" / "walker.fmu") as zf:
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        md = zf.read("modelDescription.xml").decode()
    assert "generationDateAndTime" not in md


def test_guid_and_package_follow_the_content(tmp_path):
    walker = build.build_fmu("walker", tmp_path)
    human = build.build_fmu("human_paper", tmp_path)
    assert walker.guid != human.guid and walker.package != human.package
    with zipfile.ZipFile(walker.path) as zf:
        names = zf.namelist()
        entry = zf.read("resources/slavemodule.txt").decode()
    assert f"resources/{walker.package}/models/walker/dynamics.py" in names
    assert f"resources/{walker.package}/errors.py" in names
    assert f"resources/{entry}.py" in names and entry.startswith("walker_")
    assert "binaries/linux64/walker.so" in names


class _Inconsistent(SlaveBase):
    variables = (
        parameter("m", 1.0, "furlong", "mass"),
        input_("u", None, None, "an input without start"),
        output("y", None, "output", depends_on=("m", "w")),
        output("y", None, "twice"),
        output("n", "m", "an Integer with a unit", type=VarType.INTEGER),
    )


def test_inconsistent_variables_are_refused_naming_them():
    with pytest.raises(ModelBuildError) as info:
        build.check_slave_class(_Inconsistent, "bad")
    text = str(info.value)
    assert info.value.component == "bad"
    for fragment in ("'m': unknown unit 'furlong'", "'u': a input needs a start value",
                     "'y': depends on 'm', which is not an input",
                     "'y': depends on 'w'", "'y': declared twice",
                     "'n': only Real variables have units"):
        assert fragment in text, fragment


def test_a_missing_or_broken_slave_is_a_build_error_naming_it(tmp_path):
    with pytest.raises(ModelBuildError, match="no_such_slave"):
        build.build_all(tmp_path, ["walker", "no_such_slave"])
    assert (tmp_path / "walker.fmu").is_file()  # the good ones are still built


def test_cli_builds_into_the_folder(tmp_path):
    from walkassist import cli

    assert cli.main(["build", "--out", str(tmp_path), "human_paper"]) == 0
    assert (tmp_path / "human_paper.fmu").is_file()
    assert cli.main(["build", "--out", str(tmp_path), "nope"]) == 2


def test_a_slave_module_that_does_not_import_is_a_build_error_naming_it(tmp_path, monkeypatch):
    import importlib
    import sys

    pkg_dir = tmp_path / "wa_test_slaves"
    pkg_dir.mkdir()
    (pkg_dir / "__init__.py").write_text("")
    (pkg_dir / "base.py").write_text("")  # the helper is never built
    (pkg_dir / "broken.py").write_text("def oops(:\n")
    (pkg_dir / "empty.py").write_text('"""no slave class here"""\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    fake = importlib.import_module("wa_test_slaves")
    monkeypatch.setattr(build, "_slaves_package", lambda: fake)
    assert build.discover_slaves() == ["broken", "empty"]
    with pytest.raises(ModelBuildError) as info:
        build.build_all(tmp_path / "out")
    text = str(info.value)
    assert "2 of 2 FMUs failed" in text
    assert "broken: slave module wa_test_slaves.broken cannot be imported: SyntaxError" in text
    assert "empty: slave module wa_test_slaves.empty must define exactly one SlaveBase" in text
    for name in ("wa_test_slaves", "wa_test_slaves.broken", "wa_test_slaves.empty"):
        sys.modules.pop(name, None)


def test_bounds_are_declared_in_the_model_description(fmu_paths):
    md = read_model_description(str(fmu_paths["walker"]))
    var = {v.name: v for v in md.modelVariables}
    assert (var["m"].min, var["m"].max) == ("0.0", None)        # Check.POSITIVE
    assert (var["tau_max"].min, var["tau_max"].max) == ("0.0", None)  # Check.NONNEGATIVE
    assert (var["slope_type"].min, var["slope_type"].max) == ("0", "2")
    assert var["x_start"].min is None and var["x_start"].max is None
    md = read_model_description(str(fmu_paths["controller"]))
    var = {v.name: v for v in md.modelVariables}
    assert (var["objective"].min, var["objective"].max) == ("0", "2")


def test_a_start_value_out_of_its_bounds_is_refused():
    class Bad(SlaveBase):
        model_name = "bad"
        variables = (parameter("k", 5, None, "k", type=VarType.INTEGER, min=0, max=2),
                     output("y", None, "y"))
    with pytest.raises(ModelBuildError, match="k"):
        build.check_slave_class(Bad, "bad")


def test_every_fmu_declares_the_states_it_saves(fmu_paths):
    """canGetAndSetFMUstate and canSerializeFMUstate are declared (and mean it:
    tests/app/test_checkpoints.py resumes runs from serialised states)."""
    from walkassist.cosim.fmi.description import describe_fmu

    for name, path in fmu_paths.items():
        d = describe_fmu(str(path), component=name)
        assert d.can_get_and_set_state and d.can_serialize_state, name
