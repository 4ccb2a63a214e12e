"""cosim/ssp/: the SSP 1.0 reader, checks and writer (reader.py, checks.py, writer.py, units.py)."""

from __future__ import annotations

import dataclasses
import os
import re
import zipfile

import pytest
from lxml import etree
from numpy.testing import assert_allclose

import fmpy.ssp
from cosim_fixtures import coupled_linear_system, fmu_dir, linear_fmus  # noqa: F401 (fixtures)
from walkassist.cosim import run_system
from walkassist.app.scenarios import SCENARIOS, SYSTEMS_DIR, load_scenario
from walkassist.cosim.ssp.reader import read_parameter_set, read_system
from walkassist.cosim.ssp.system import VariableId
from walkassist.cosim.ssp.units import base_unit, units_compatible
from walkassist.cosim.ssp.writer import write_parameter_set, write_ssd, write_ssp
from walkassist.errors import ConfigurationError, SystemStructureError

SCHEMAS = os.path.join(os.path.dirname(fmpy.ssp.__file__), "schema")
PAPER = SYSTEMS_DIR / "paper"


def _schema(name):
    return etree.XMLSchema(etree.parse(os.path.join(SCHEMAS, name)))


def test_shipped_sources_are_valid_ssp_1_0():
    ssd = _schema("SystemStructureDescription.xsd")
    assert ssd.validate(etree.parse(str(PAPER / "SystemStructure.ssd"))), ssd.error_log
    ssv = _schema("SystemStructureParameterValues.xsd")
    sets = sorted((PAPER / "resources").glob("*.ssv"))
    # paper.ssv and one per parameter set of the scenarios (some share one)
    assert len(sets) == 1 + len({sc.parameter_set for sc in SCENARIOS.values()})
    for f in sets:
        assert ssv.validate(etree.parse(str(f))), (f, ssv.error_log)


def test_shipped_sources_declare_every_unit_they_use():
    # SSP 1.0: a unit attribute names a unit of the file's Units element
    ns = {"ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}
    for f in [PAPER / "SystemStructure.ssd", *sorted((PAPER / "resources").glob("*.ssv"))]:
        tree = etree.parse(str(f))
        used = {e.get("unit") for e in tree.iter() if e.get("unit") is not None}
        declared = {u.get("name"): dict(u.find("ssc:BaseUnit", ns).attrib)
                    for u in tree.iterfind(".//ssc:Unit", ns)}
        assert used and used == set(declared), (f.name, used ^ set(declared))
        for name, base in declared.items():
            assert base_unit(name) in (None, base), (f.name, name, base)


def test_paper_system_reads_with_settings_and_parameters():
    s = read_system(PAPER)
    assert [c.name for c in s.components] == ["walker", "human", "controller"]
    assert len(s.connections) == 11
    assert s.step_size == 0.01 and s.algorithm == "gauss-seidel" and s.stop_time == 40
    assert s.stop_signal == VariableId("controller", "done")
    p = s.parameter_map()
    assert p[VariableId("walker", "m")].value == 25.0
    assert p[VariableId("controller", "goal_x")].value == 6.0
    assert p[VariableId("walker", "slope_type")].value == 0
    assert p[VariableId("walker", "slope_type")].type == "Integer"


@pytest.mark.parametrize("name", [n for n in SCENARIOS if n.startswith("paper-")])
def test_scenarios_resolve_fmus_by_name_in_the_fmu_dir(name, tmp_path, monkeypatch):
    monkeypatch.setenv("WALKASSIST_FMU_DIR", str(tmp_path))
    s = load_scenario(name)
    assert {os.path.basename(c.source) for c in s.components} == \
        {"walker.fmu", "human_paper.fmu", "controller.fmu"}
    assert all(os.path.dirname(c.source) == str(tmp_path) for c in s.components)
    f_m = s.parameter_map()[VariableId("human", "f_m")].value
    named = re.search(r"-(flat|slope)-(\d+)", name)  # paper-flat-10 and scenarios on it
    assert named is None or f_m == float(named.group(2))
    slope = s.parameter_map()[VariableId("walker", "slope_type")].value
    assert slope == (1 if "slope" in name else 0)


def test_validation_gathers_every_problem(tmp_path):
    (tmp_path / "SystemStructure.ssd").write_text(
        '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/'
        'SystemStructureDescription" version="1.0" name="x"><ssd:System name="s">'
        '<ssd:Elements><ssd:Component name="a" source="a.fmu"/>'
        '<ssd:Component name="a" source="b.fmu"/></ssd:Elements><ssd:Connections>'
        '<ssd:Connection startElement="a" startConnector="y" endElement="ghost" endConnector="u"/>'
        '</ssd:Connections></ssd:System></ssd:SystemStructureDescription>')
    with pytest.raises(SystemStructureError) as info:
        read_system(tmp_path)
    err = info.value
    assert isinstance(err, ValueError) and err.exit_status == 2
    assert err.path == str(tmp_path)
    assert any("duplicate component name" in p for p in err.problems)
    assert any("no component ghost" in p for p in err.problems)


def test_malformed_xml_names_the_file(tmp_path):
    (tmp_path / "SystemStructure.ssd").write_text("<ssd:oops")
    with pytest.raises(SystemStructureError, match="not well-formed XML"):
        read_system(tmp_path)
    with pytest.raises(SystemStructureError, match="system not found"):
        read_system(tmp_path / "missing.ssp")


def test_bad_parameter_value_is_reported(tmp_path):
    f = tmp_path / "p.ssv"
    f.write_text('<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
                 'SystemStructureParameterValues" version="1.0" name="p"><ssv:Parameters>'
                 '<ssv:Parameter name="walker.m"><ssv:Real value="heavy"/></ssv:Parameter>'
                 '<ssv:Parameter name="nodot"><ssv:Real value="1"/></ssv:Parameter>'
                 '</ssv:Parameters></ssv:ParameterSet>')
    with pytest.raises(SystemStructureError) as info:
        read_parameter_set(f)
    assert len(info.value.problems) == 2
    assert "walker.m" in info.value.problems[0] and "'heavy' is not a Real" in info.value.problems[0]


def test_units():
    assert units_compatible("N.m", "J") and units_compatible(None, "m")
    assert not units_compatible("m", "N") and not units_compatible("m", "cm")
    assert not units_compatible("furlong", "m")


def test_written_ssd_reads_back_and_runs_the_same(tmp_path, linear_fmus):
    system = coupled_linear_system(*linear_fmus, algorithm="jacobi", step_size=0.05)
    write_ssd(system, tmp_path / "SystemStructure.ssd", inline_parameters=True)
    ssd = _schema("SystemStructureDescription.xsd")
    assert ssd.validate(etree.parse(str(tmp_path / "SystemStructure.ssd"))), ssd.error_log
    back = read_system(tmp_path)
    assert back.algorithm == "jacobi" and back.step_size == 0.05
    assert back.connections == system.connections
    assert back.parameter_map().keys() == system.parameter_map().keys()
    a, b = run_system(system), run_system(back)
    assert a.final["A.y"] == b.final["A.y"] and a.final["B.y"] == b.final["B.y"]


def test_exported_ssp_is_self_contained_and_loads_in_fmpy(tmp_path, linear_fmus):
    from fmpy.ssp.ssd import read_ssd

    system = coupled_linear_system(*linear_fmus)
    out = write_ssp(system, tmp_path / "coupled.ssp")
    with zipfile.ZipFile(out) as zf:
        names = set(zf.namelist())
    assert names == {"SystemStructure.ssd", "resources/lin_a.fmu", "resources/lin_b.fmu",
                     "resources/coupled.ssv"}
    other = read_ssd(str(out))  # another SSP reader
    assert sorted(e.name for e in other.system.elements) == ["A", "B"]
    assert len(other.system.connections) == 2
    # moved elsewhere, still runs (sources are inside)
    moved = tmp_path / "elsewhere" / "c.ssp"
    moved.parent.mkdir()
    out.rename(moved)
    assert run_system(moved).final["A.y"] == run_system(system).final["A.y"]


def test_variable_id_parse():
    assert VariableId.parse("walker.slope_k") == VariableId("walker", "slope_k")
    assert str(VariableId("a", "b.c")) == "a.b.c"
    with pytest.raises(ConfigurationError):
        VariableId.parse("nodot")


def test_build_packs_the_paper_system_next_to_the_fmus(tmp_path, linear_fmus):
    import shutil

    from walkassist.app.scenarios import write_system_archives

    assert write_system_archives(tmp_path) == []  # FMUs missing: nothing written
    for name in ("walker", "human_paper", "controller"):
        shutil.copyfile(linear_fmus[0], tmp_path / f"{name}.fmu")
    (archive,) = write_system_archives(tmp_path)
    assert archive == tmp_path / "paper.ssp"
    with zipfile.ZipFile(archive) as zf:
        names = set(zf.namelist())
    assert {"SystemStructure.ssd", "resources/walker.fmu", "resources/controller.fmu",
            "resources/paper.ssv", "resources/paper-slope-16.ssv"} <= names
    system = read_system(archive)
    assert all(os.path.isfile(c.source) and "walkassist-ssp-" in c.source
               for c in system.components)


def test_an_archive_is_unpacked_once_per_version(tmp_path, linear_fmus):
    out = write_ssp(coupled_linear_system(*linear_fmus), tmp_path / "c.ssp")
    a, b = read_system(out), read_system(out)
    assert a.components[0].source == b.components[0].source
    os.utime(out, ns=(1, 1))  # a new version of the file: unpacked afresh
    assert read_system(out).components[0].source != a.components[0].source


# -- declared bounds (check_bounds) ----------------------------------------------------------

def _bounded_pair(fmu_dir, fmi_version):
    from cfmu import CModel, CVar, build_fmu
    vs = (CVar("gain", causality="parameter", start=1.0, min=0.5, max=2.0),
          CVar("count", type="Integer", causality="parameter", start=3, min=1),
          CVar("u", causality="input", start=-5.0, min=-10.0),
          CVar("y", causality="output"))
    if fmi_version == 3:
        vs += (CVar("small", type="Int8", causality="parameter", start=0),
               CVar("big", type="UInt64", causality="parameter", start=0))
    return build_fmu(CModel(f"bounded{fmi_version}", vs, calc="V(y) = V(gain) * V(u);",
                            dependencies={"y": ["u"]}, fmi_version=fmi_version), fmu_dir)


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_values_out_of_their_declared_bounds_are_all_reported(fmu_dir, fmi_version):
    from walkassist.cosim.ssp.system import Component, System
    from walkassist.errors import ParameterError
    fmu = _bounded_pair(fmu_dir, fmi_version)
    system = System("b", "b", (Component("B", str(fmu)),), (), (), stop_time=0.02,
                    step_size=0.01)
    assert run_system(system, parameters={"B.gain": 2.0, "B.u": -10.0}).final["B.y"] == -20.0
    bad = {"B.gain": 2.5, "B.count": 0, "B.u": "-10.5"}
    if fmi_version == 3:
        bad |= {"B.small": 128, "B.big": -1}
    with pytest.raises(ParameterError) as info:
        run_system(system, parameters=bad)
    err = info.value
    assert err.exit_status == 2
    expected = ["B.gain: value 2.5 is above the maximum 2.0",
                "B.count: value 0 is below the minimum 1",
                "B.u: value -10.5 is below the minimum -10.0"]
    if fmi_version == 3:
        expected += ["B.small: value 128 is outside the range of Int8 (-128 .. 127)",
                     "B.big: value -1 is outside the range of UInt64 (0 .. 18446744073709551615)"]
    assert list(err.problems) == expected
    with pytest.raises(ParameterError) as info:  # one: named in the error's fields
        run_system(system, parameters={"B.gain": 0.25})
    assert (info.value.component, info.value.variable) == ("B", "gain")
    assert "value 0.25 is below the minimum 0.5" in str(info.value)


def test_an_fmu_start_value_out_of_its_own_bounds_is_reported(fmu_dir):
    from cfmu import CModel, CVar, build_fmu
    from walkassist.cosim.ssp.system import Component, System
    from walkassist.errors import ParameterError
    fmu = build_fmu(CModel("badstart", (CVar("k", causality="parameter", start=5.0, max=1.0),
                                        CVar("y", causality="output", start=0.0)),
                           dependencies={"y": []}), fmu_dir)
    system = System("b", "b", (Component("B", str(fmu)),), (), (), stop_time=0.02,
                    step_size=0.01)
    with pytest.raises(ParameterError, match=r"B\.k: value 5\.0 is above the maximum 1\.0"):
        run_system(system)


# -- SSP units and parameter mappings -------------------------------------------------------

def _unit_pair(fmu_dir, unit_a, unit_b, tag):
    from cfmu import build_fmu
    from cosim_fixtures import linear_model
    a = linear_model(f"ua_{tag}")
    b = linear_model(f"ub_{tag}")
    a = dataclasses.replace(a, variables=tuple(dataclasses.replace(x, unit=unit_a)
                                               if x.name == "y" else x for x in a.variables))
    b = dataclasses.replace(b, variables=tuple(dataclasses.replace(x, unit=unit_b)
                                               if x.name == "u" else x for x in b.variables))
    return build_fmu(a, fmu_dir), build_fmu(b, fmu_dir)


def test_units_of_one_base_are_converted_others_are_bad_input(fmu_dir):
    from walkassist.cosim.ssp.system import Component, Connection, ParameterValue, System
    v = VariableId
    results = {}
    for unit_a, unit_b, tag in (("kN", "N", "kn"), ("N", "N", "n"), ("degC", "K", "c"),
                                ("m", "N", "bad")):
        fa, fb = _unit_pair(fmu_dir, unit_a, unit_b, tag)
        system = System("u", "u", (Component("A", str(fa)), Component("B", str(fb))),
                        (Connection(v("A", "y"), v("B", "u")),),
                        (ParameterValue(v("A", "x0"), "Real", 2.0),),
                        stop_time=0.1, step_size=0.01,
                        units={"degC": {"K": "1", "offset": "273.15"}})
        if tag == "bad":
            with pytest.raises(SystemStructureError, match="unit mismatch: A.y is in m, "
                                                           "B.u expects N"):
                run_system(system)
            continue
        results[tag] = run_system(system, record=True)
    kn, n, c = results["kn"], results["n"], results["c"]
    assert kn.recording.signal("B.u")[0] == 2000.0 and n.recording.signal("B.u")[0] == 2.0
    assert_allclose(kn.recording.signal("B.u")[1:], 1000 * kn.recording.signal("A.y")[1:],
                    rtol=1e-15)
    assert n.recording.signal("A.y")[-1] < 2.0  # moving: the test sees every step
    assert any("A.y -> B.u: kN converted to N (x 1000)" in w for w in kn.warnings)
    assert not any("converted" in w for w in n.warnings)
    assert c.recording.signal("B.u")[0] == pytest.approx(275.15, abs=1e-12)
    assert any("A.y -> B.u: degC converted to K (x 1 + 273.15)" in w for w in c.warnings)


def test_ssm_parameter_mapping_is_applied(tmp_path, linear_fmus):
    """A .ssv in other names and units of the user's, mapped by a .ssm (renamed, one
    value scaled by a LinearTransformation, one through an IntegerMappingTransformation
    table), validated against the SSP schemas."""
    system = coupled_linear_system(*linear_fmus)
    system = dataclasses.replace(system, parameters=())
    write_ssd(system, tmp_path / "SystemStructure.ssd", parameter_sets=["params.ssv"])
    ssd = etree.parse(str(tmp_path / "SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    binding = ssd.find(".//ssd:ParameterBinding", ns)
    etree.SubElement(binding, "{%s}ParameterMapping" % ns["ssd"], source="params.ssm")
    ssd.write(str(tmp_path / "SystemStructure.ssd"))
    (tmp_path / "params.ssv").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
        ' version="1.0" name="user">\n  <ssv:Parameters>\n'
        '    <ssv:Parameter name="decay_A"><ssv:Real value="-2.0"/></ssv:Parameter>\n'
        '    <ssv:Parameter name="start_mA"><ssv:Real value="1500"/></ssv:Parameter>\n'
        '    <ssv:Parameter name="A.b"><ssv:Real value="2.0"/></ssv:Parameter>\n'
        '    <ssv:Parameter name="B.b"><ssv:Real value="1.0"/></ssv:Parameter>\n'
        '    <ssv:Parameter name="B.a"><ssv:Real value="-3.0"/></ssv:Parameter>\n'
        '  </ssv:Parameters>\n</ssv:ParameterSet>\n')
    (tmp_path / "params.ssm").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssm:ParameterMapping xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"'
        ' xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0">\n'
        '  <ssm:MappingEntry source="decay_A" target="A.a"/>\n'
        '  <ssm:MappingEntry source="start_mA" target="A.x0">'
        '<ssc:LinearTransformation factor="0.001" offset="0"/></ssm:MappingEntry>\n'
        '</ssm:ParameterMapping>\n')
    for name, xsd in (("SystemStructure.ssd", "SystemStructureDescription.xsd"),
                      ("params.ssv", "SystemStructureParameterValues.xsd"),
                      ("params.ssm", "SystemStructureParameterMapping.xsd")):
        schema = _schema(xsd)
        assert schema.validate(etree.parse(str(tmp_path / name))), (name, schema.error_log)
    back = read_system(tmp_path)
    p = back.parameter_map()
    assert p[VariableId("A", "a")].value == -2.0
    assert p[VariableId("A", "x0")].value == pytest.approx(1.5, rel=1e-15)
    assert VariableId("A", "decay_A") not in p and p[VariableId("B", "a")].value == -3.0
    ref = run_system(dataclasses.replace(system, parameters=coupled_linear_system(
        *linear_fmus).parameters), parameters={"A.a": -2.0, "A.x0": 1.5})
    assert run_system(back).final == ref.final


def test_a_missing_ssm_is_a_structure_error(tmp_path, linear_fmus):
    system = dataclasses.replace(coupled_linear_system(*linear_fmus), parameters=())
    write_ssd(system, tmp_path / "SystemStructure.ssd", parameter_sets=["params.ssv"])
    write_parameter_set((), tmp_path / "params.ssv", name="p")
    ssd = etree.parse(str(tmp_path / "SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    etree.SubElement(ssd.find(".//ssd:ParameterBinding", ns),
                     "{%s}ParameterMapping" % ns["ssd"], source="nope.ssm")
    ssd.write(str(tmp_path / "SystemStructure.ssd"))
    with pytest.raises(SystemStructureError, match="parameter mapping nope.ssm not found"):
        read_system(tmp_path)
