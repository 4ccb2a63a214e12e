"""cosim/ssp/units.py, and the .ssm parameter mappings of cosim/ssp/reader.py: unit
conversions on connections (factors, offsets; also on a manipulated connection) and
parameter mappings (linear transformations, mapping tables), each against values worked
out by hand, through the real master."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from lxml import etree

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import fmu_dir  # noqa: F401 (fixture)
from walkassist.cosim import run_system
from walkassist.cosim.scenario import parse_scenario
from walkassist.cosim.ssp.reader import read_system
from walkassist.cosim.ssp.system import Component, Connection, ParameterValue, System, VariableId
from walkassist.cosim.ssp.units import unit_conversion
from walkassist.cosim.ssp.writer import write_ssd
from walkassist.errors import SystemStructureError

V = VariableId
#: degF in base units: 1 degF = 5/9 K, 0 degF = 459.67 * 5/9 K
DEG_F = {"K": "1", "factor": repr(5 / 9), "offset": repr(459.67 * 5 / 9)}
DEG_C = {"K": "1", "offset": "273.15"}


def _pair(fmu_dir, unit_a, unit_b, tag):
    """A: y = y0 + 10 (t + h) [unit_a]; B receives it as u [unit_b] (recorded)."""
    a = build_fmu(CModel(f"usrc_{tag}", (
        CVar("y0", causality="parameter", start=100.0),
        CVar("y", causality="output", start=0.0, unit=unit_a)),
        init="V(y) = V(y0);", step="V(y) = V(y0) + 10.0 * (t + h);",
        dependencies={"y": []}), fmu_dir)
    b = build_fmu(CModel(f"usnk_{tag}", (
        CVar("u", causality="input", start=0.0, unit=unit_b),
        CVar("z", causality="output", start=0.0)),
        step="V(z) = V(u);", dependencies={"z": []}), fmu_dir)
    return System("u", "u", (Component("A", str(a)), Component("B", str(b))),
                  (Connection(V("A", "y"), V("B", "u")),), (), stop_time=0.05, step_size=0.01,
                  units={"degC": DEG_C, "degF": DEG_F})


#: (unit of A.y, unit of B.u, what B receives for y, by hand; y0 = 100: the first value)
CASES = [("degC", "K", lambda y: y + 273.15, 373.15),
         ("K", "degC", lambda y: y - 273.15, -173.15),
         ("degC", "degF", lambda y: 1.8 * y + 32.0, 212.0),
         ("degF", "degC", lambda y: (y - 32.0) / 1.8, 37.77777777777778),
         ("kN", "N", lambda y: 1000.0 * y, 100_000.0),
         ("mm", "m", lambda y: 0.001 * y, 0.1),
         ("km/h", "m/s", lambda y: y / 3.6, 27.77777777777778),
         ("deg", "rad", lambda y: y * np.pi / 180.0, 1.7453292519943295),
         ("N.m", "J", lambda y: y, 100.0)]


@pytest.mark.parametrize("unit_a, unit_b, by_hand, first", CASES,
                         ids=[f"{a}->{b}" for a, b, _, _ in CASES])
def test_a_connection_converts_factors_and_offsets_as_worked_out_by_hand(
        fmu_dir, unit_a, unit_b, by_hand, first):  # noqa: F811
    tag = f"{unit_a}_{unit_b}".replace("/", "p").replace(".", "")
    r = run_system(_pair(fmu_dir, unit_a, unit_b, tag), record=True)
    y, u = r.recording.signal("A.y"), r.recording.signal("B.u")
    assert y.tolist() == pytest.approx([100.0, 100.1, 100.2, 100.3, 100.4, 100.5], abs=1e-12)
    assert u[0] == pytest.approx(first, rel=1e-14)
    np.testing.assert_allclose(u, by_hand(y), rtol=1e-14, atol=1e-12)
    converted = [w for w in r.warnings if "converted" in w]
    assert len(converted) == (unit_a != "N.m")


def test_conversion_factor_and_offset_of_one_unit_into_another():
    units = {"degC": DEG_C, "degF": DEG_F}
    f, o = unit_conversion("degC", "degF", units)
    assert (f, o) == pytest.approx((1.8, 32.0), rel=1e-14)
    f, o = unit_conversion("degF", "K", units)
    assert (f, o) == pytest.approx((5 / 9, 459.67 * 5 / 9), rel=1e-14)
    assert unit_conversion("N", "kN") == pytest.approx((0.001, 0.0))
    assert unit_conversion("J", "N.m") == (1.0, 0.0)
    assert unit_conversion("furlong", "furlong") == (1.0, 0.0)  # unknown, but the same
    for a, b in (("Hz", "rad/s"), ("m", "N"), ("kg", "m"), ("K", "s"), ("m", "furlong")):
        assert unit_conversion(a, b, units) is None, (a, b)


@pytest.mark.parametrize("bad", [("Hz", "rad/s"), ("kg", "g.m")])
def test_units_of_other_exponents_are_a_unit_mismatch(fmu_dir, bad):  # noqa: F811
    system = _pair(fmu_dir, bad[0], bad[1], "bad_" + "".join(c for c in "".join(bad)
                                                             if c.isalnum()))
    system = dataclasses.replace(system, units={**system.units, "g.m": {"kg": "1", "m": "1",
                                                                       "factor": "0.001"}})
    with pytest.raises(SystemStructureError, match=f"unit mismatch: A.y is in {bad[0]}"):
        run_system(system)


@pytest.mark.parametrize("target", ["A.y -> B.u", "B.u", "A.y"])
def test_a_manipulated_converting_connection_manipulates_the_value_in_the_receiver_s_unit(
        fmu_dir, target):  # noqa: F811
    system = _pair(fmu_dir, "degC", "K", "manip")
    sc = parse_scenario({"manipulator": [
        {"target": target, "type": "gain", "factor": 2.0},
        {"target": target, "type": "bias", "offset": -1.0, "start": 0.02}]})
    r = run_system(system, record=True, events=sc)
    y, u = r.recording.signal("A.y"), r.recording.signal("B.u")
    expected = 2.0 * (y + 273.15)
    expected[3:] -= 1.0   # the bias from the step starting at 0.02 s (row 3)
    np.testing.assert_allclose(u, expected, rtol=1e-14)
    assert u[0] == pytest.approx(746.3, rel=1e-14)


# -- .ssm parameter mappings -----------------------------------------------------------

def _echo(fmu_dir):
    return build_fmu(CModel("ssm_echo", (
        CVar("temp", causality="parameter", start=0.0, unit="K"),
        CVar("len", causality="parameter", start=0.0, unit="m"),
        CVar("gear", "Integer", "parameter", start=0),
        CVar("rev", "Integer", "parameter", start=0),
        CVar("on", "Boolean", "parameter", start=False),
        CVar("temp_out", causality="output", start=0.0),
        CVar("len_out", causality="output", start=0.0),
        CVar("gear_out", "Integer", "output", start=0),
        CVar("rev_out", "Integer", "output", start=0),
        CVar("on_out", "Boolean", "output", start=False)),
        init="V(temp_out) = V(temp); V(len_out) = V(len); V(gear_out) = V(gear); "
             "V(rev_out) = V(rev); V(on_out) = V(on);",
        step="V(temp_out) = V(temp); V(len_out) = V(len); V(gear_out) = V(gear); "
             "V(rev_out) = V(rev); V(on_out) = V(on);",
        dependencies={n: [] for n in ("temp_out", "len_out", "gear_out", "rev_out", "on_out")}),
        fmu_dir)


SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
  version="1.0" name="user"><ssv:Parameters>
  <ssv:Parameter name="celsius"><ssv:Real value="20.5"/></ssv:Parameter>
  <ssv:Parameter name="millimetres"><ssv:Real value="1500"/></ssv:Parameter>
  <ssv:Parameter name="gear_name"><ssv:Integer value="2"/></ssv:Parameter>
  <ssv:Parameter name="E.rev"><ssv:Integer value="7"/></ssv:Parameter>
  <ssv:Parameter name="off"><ssv:Boolean value="true"/></ssv:Parameter>
</ssv:Parameters></ssv:ParameterSet>
"""
SSM = """<?xml version="1.0" encoding="UTF-8"?>
<ssm:ParameterMapping xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0">
  <ssm:MappingEntry source="celsius" target="E.temp">
    <ssc:LinearTransformation factor="1" offset="273.15"/></ssm:MappingEntry>
  <ssm:MappingEntry source="millimetres" target="E.len">
    <ssc:LinearTransformation factor="0.001" offset="-0.25"/></ssm:MappingEntry>
  <ssm:MappingEntry source="gear_name" target="E.gear">
    <ssc:IntegerMappingTransformation>
      <ssc:MapEntry source="1" target="10"/><ssc:MapEntry source="2" target="20"/>
    </ssc:IntegerMappingTransformation></ssm:MappingEntry>
  <ssm:MappingEntry source="E.rev" target="E.rev">
    <ssc:IntegerMappingTransformation>
      <ssc:MapEntry source="1" target="-1"/>
    </ssc:IntegerMappingTransformation></ssm:MappingEntry>
  <ssm:MappingEntry source="off" target="E.on">
    <ssc:BooleanMappingTransformation>
      <ssc:MapEntry source="true" target="false"/><ssc:MapEntry source="false" target="true"/>
    </ssc:BooleanMappingTransformation></ssm:MappingEntry>
</ssm:ParameterMapping>
"""


def test_ssm_linear_transformations_and_mapping_tables_as_worked_out_by_hand(
        fmu_dir, tmp_path):  # noqa: F811
    system = System("m", "m", (Component("E", str(_echo(fmu_dir))),), (), (),
                    stop_time=0.02, step_size=0.01)
    write_ssd(system, tmp_path / "SystemStructure.ssd", parameter_sets=["user.ssv"])
    ssd = etree.parse(str(tmp_path / "SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    etree.SubElement(ssd.find(".//ssd:ParameterBinding", ns),
                     "{%s}ParameterMapping" % ns["ssd"], source="user.ssm")
    ssd.write(str(tmp_path / "SystemStructure.ssd"))
    (tmp_path / "user.ssv").write_text(SSV)
    (tmp_path / "user.ssm").write_text(SSM)
    back = read_system(tmp_path)
    p = {str(k): v.value for k, v in back.parameter_map().items()}
    assert p["E.temp"] == pytest.approx(293.65, rel=1e-15)      # 20.5 degC in K
    assert p["E.len"] == pytest.approx(1.25, rel=1e-15)         # 1500 mm - 0.25 m
    assert p["E.gear"] == 20 and p["E.rev"] == 7 and p["E.on"] is False  # 7: not in the table
    final = run_system(back).final
    assert final["E.temp_out"] == pytest.approx(293.65, rel=1e-15)
    assert final["E.len_out"] == pytest.approx(1.25, rel=1e-15)
    assert (final["E.gear_out"], final["E.rev_out"], final["E.on_out"]) == (20, 7, False)
