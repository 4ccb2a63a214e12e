"""cosim/fmi/fmi3.py: the FMI 3.0 binding, every variable type with its own call, arrays,
termination, and the refusal of clocks; through the real master."""

from __future__ import annotations

import ctypes
import math
import struct

import numpy as np
import pytest
from fmpy.fmi3 import FMU3Slave
from fmpy import extract
from numpy.testing import assert_allclose

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import fmu_dir  # noqa: F401 (fixture)
from walkassist import cli
from walkassist.cosim import run_system
from walkassist.cosim.fmi.description import describe_fmu
from walkassist.cosim.isolation.master import Isolation
from walkassist.cosim.ssp.system import Component, Connection, System, VariableId
from walkassist.errors import FMUError, SystemStructureError

v = VariableId


def f32(x: float) -> float:
    """``x`` rounded to the nearest Float32."""
    return struct.unpack("f", struct.pack("f", x))[0]


#: one FMU pair per type family: (name, FMI 3.0 type, value set at the source)
FAMILIES = {
    "float": [("f32_max", "Float32", f32(3.4028234663852886e38)),
              ("f32_tiny", "Float32", f32(1.401298464324817e-45)),
              ("f32_third", "Float32", f32(1 / 3)),
              ("f64_max", "Float64", -1.7976931348623157e308),
              ("f64_tiny", "Float64", 5e-324)],
    "signed": [("i8", "Int8", -128), ("i8_hi", "Int8", 127), ("i16", "Int16", -32768),
               ("i32", "Int32", -2**31), ("i64_lo", "Int64", -2**63),
               ("i64_hi", "Int64", 2**63 - 1)],
    "unsigned": [("u8", "UInt8", 255), ("u16", "UInt16", 65535), ("u32", "UInt32", 2**32 - 1),
                 ("u64", "UInt64", 2**64 - 1), ("u64_odd", "UInt64", 2**64 - 3)],
    "boolean": [("b", "Boolean", True)],
    "string": [("s", "String", "grüß dich, walker")],
    "binary": [("bin", "Binary", b"\x00\xff\x7f walk\x00")],
    "enumeration": [("e", "Enumeration", 3)],
}
_DEFAULT = {"Boolean": False, "String": "x", "Binary": "00"}
_ENUMS = {"Mode": (("passive", 1), ("active", 2), ("done", 3))}


def _copy(dst: str, src: str, type_: str) -> str:
    if type_ == "String":
        return f"strcpy(V({dst}), V({src}));"
    if type_ == "Binary":
        return f"memcpy(V({dst}), V({src}), N({src})); N({dst}) = N({src});"
    return f"V({dst}) = V({src});"


def _var(name, type_, causality, **kw):
    return CVar(name, type=type_, causality=causality, start=_DEFAULT.get(type_, 0),
                declared_type="Mode" if type_ == "Enumeration" else None, **kw)


def family_pair(family: str, out_dir):
    """Source S: parameter p_<n> -> output y_<n>; sink K: input u_<n> -> output z_<n>."""
    items = FAMILIES[family]
    src = CModel(f"src_{family}", tuple(
        x for n, t, _ in items for x in (_var(f"p_{n}", t, "parameter"),
                                         CVar(f"y_{n}", type=t, causality="output",
                                              declared_type="Mode" if t == "Enumeration" else None))),
        calc=" ".join(_copy(f"y_{n}", f"p_{n}", t) for n, t, _ in items),
        dependencies={f"y_{n}": [] for n, _, _ in items}, fmi_version=3, enumerations=_ENUMS)
    sink = CModel(f"sink_{family}", tuple(
        x for n, t, _ in items for x in (_var(f"u_{n}", t, "input"),
                                         CVar(f"z_{n}", type=t, causality="output",
                                              declared_type="Mode" if t == "Enumeration" else None))),
        calc=" ".join(_copy(f"z_{n}", f"u_{n}", t) for n, t, _ in items),
        dependencies={f"z_{n}": [f"u_{n}"] for n, _, _ in items}, fmi_version=3,
        enumerations=_ENUMS)
    return build_fmu(src, out_dir), build_fmu(sink, out_dir)


@pytest.mark.parametrize("isolated", [False, True], ids=["in-process", "isolated"])
@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_type_family_is_read_written_and_connected_with_its_own_call(family, isolated,
                                                                           fmu_dir):
    src, sink = family_pair(family, fmu_dir)
    items = FAMILIES[family]
    d = describe_fmu(sink)
    assert [d.variable(f"u_{n}").fmi_type for n, _, _ in items] == [t for _, t, _ in items]
    system = System(family, family, (Component("S", str(src)), Component("K", str(sink))),
                    tuple(Connection(v("S", f"y_{n}"), v("K", f"u_{n}")) for n, _, _ in items),
                    (), stop_time=0.03, step_size=0.01)
    result = run_system(system, parameters={f"S.p_{n}": value for n, _, value in items},
                        record=True, isolation=Isolation(isolate=("all",)) if isolated else None)
    for n, t, value in items:
        got = result.final[f"K.z_{n}"]
        assert got == value and type(got) is type(value), (n, got, value)
        assert result.final[f"S.y_{n}"] == value
        assert result.recording.signal(f"K.z_{n}")[-1] == value


def test_float32_and_float64_connect_both_ways(fmu_dir):
    """Float64 -> Float32 is rounded to the nearest Float32, Float32 -> Float64 exact."""
    a = build_fmu(CModel("f6432_a", (CVar("p", "Float64", "parameter", start=0.0),
                                     CVar("q", "Float32", "parameter", start=0.0),
                                     CVar("y64", "Float64", "output"),
                                     CVar("y32", "Float32", "output")),
                         calc="V(y64) = V(p); V(y32) = V(q);",
                         dependencies={"y64": [], "y32": []}, fmi_version=3), fmu_dir)
    b = build_fmu(CModel("f6432_b", (CVar("u32", "Float32", "input", start=0.0),
                                     CVar("u64", "Float64", "input", start=0.0)),
                         fmi_version=3), fmu_dir)
    system = System("f", "f", (Component("A", str(a)), Component("B", str(b))),
                    (Connection(v("A", "y64"), v("B", "u32")),
                     Connection(v("A", "y32"), v("B", "u64"))), (), stop_time=0.02, step_size=0.01)
    r = run_system(system, parameters={"A.p": 0.1, "A.q": f32(1 / 3)})
    assert r.final["B.u32"] == f32(0.1) != 0.1
    assert r.final["B.u64"] == f32(1 / 3)


def test_mismatched_types_are_bad_input(fmu_dir, tmp_path, capsys):
    src, _ = family_pair("signed", fmu_dir)
    _, sink = family_pair("unsigned", fmu_dir)
    system = System("m", "m", (Component("S", str(src)), Component("K", str(sink))),
                    (Connection(v("S", "y_i8"), v("K", "u_u8")),), (), stop_time=0.02,
                    step_size=0.01)
    with pytest.raises(SystemStructureError) as info:
        run_system(system)
    assert "K.u_u8: type mismatch: S.y_i8 is Int8, K.u_u8 is UInt8" in str(info.value)
    assert info.value.exit_status == 2


# -- arrays: a state-space model -------------------------------------------------------------

A = [[-1.0, 0.5, 0.0], [-0.5, -2.0, 0.3], [0.1, 0.0, -0.7]]
B = [[1.0, 0.0], [0.0, 2.0], [0.5, -1.0]]
C = [[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]
D = [[0.0, 0.1], [0.0, 0.0]]
X0 = [1.0, -1.0, 0.5]


def state_space_fmu(out_dir, *, inputs=2):
    """x' = A x + B u (explicit midpoint per step), y = C x + D u; the number of states
    n is a structural parameter, u (2) and y (2) fixed-size arrays."""
    n = "n"
    model = CModel("statespace" + ("" if inputs == 2 else f"{inputs}"), (
        CVar("n", "UInt64", "structuralParameter", start=3),
        CVar("A", "Float64", "parameter", start=0.0, shape=(n, n)),
        CVar("B", "Float64", "parameter", start=0.0, shape=(n, inputs)),
        CVar("C", "Float64", "parameter", start=0.0, shape=(2, n)),
        CVar("D", "Float64", "parameter", start=0.0, shape=(2, inputs)),
        CVar("x0", "Float64", "parameter", start=0.0, shape=(n,)),
        CVar("u", "Float64", "input", start=0.0, shape=(inputs,)),
        CVar("y", "Float64", "output", shape=(2,)),
        CVar("x", "Float64", "local", shape=(n,)),
    ), init="for (int i = 0; i < (int)V(n); i++) V(x)[i] = V(x0)[i];",
        calc=f"""int n = (int)V(n); int m = {inputs};
        for (int i = 0; i < 2; i++) {{ double s = 0;
            for (int j = 0; j < n; j++) s += V(C)[i*n+j] * V(x)[j];
            for (int k = 0; k < m; k++) s += V(D)[i*m+k] * V(u)[k];
            V(y)[i] = s; }}""",
        step=f"""int n = (int)V(n); int m = {inputs}; double k1[16], xm[16];
        for (int i = 0; i < n; i++) {{ double s = 0;
            for (int j = 0; j < n; j++) s += V(A)[i*n+j] * V(x)[j];
            for (int k = 0; k < m; k++) s += V(B)[i*m+k] * V(u)[k];
            k1[i] = s; xm[i] = V(x)[i] + 0.5 * h * s; }}
        for (int i = 0; i < n; i++) {{ double s = 0;
            for (int j = 0; j < n; j++) s += V(A)[i*n+j] * xm[j];
            for (int k = 0; k < m; k++) s += V(B)[i*m+k] * V(u)[k];
            V(x)[i] += h * s; }}""",
        dependencies={"y": ["u"]}, fmi_version=3)
    return build_fmu(model, out_dir)


def wave_fmu(out_dir):
    """w = [sin(t), cos(2 t)] at its current time: a vector source."""
    return build_fmu(CModel("wave", (CVar("w", "Float64", "output", shape=(2,)),),
                            calc="V(w)[0] = sin(c->time); V(w)[1] = cos(2.0 * c->time);",
                            dependencies={"w": []}, fmi_version=3), out_dir)


def _flat(m):
    return [x for row in m for x in row]


def test_state_space_arrays_match_a_bare_fmpy_loop(fmu_dir, tmp_path):
    ss, wave = state_space_fmu(fmu_dir), wave_fmu(fmu_dir)
    d = describe_fmu(ss)
    assert d.variable("A").shape == (3, 3) and d.variable("y").shape == (2,)
    h, n_steps = 0.01, 200
    system = System("ss", "ss", (Component("W", str(wave)), Component("P", str(ss))),
                    (Connection(v("W", "w"), v("P", "u")),), (),
                    stop_time=h * n_steps, step_size=h, algorithm="jacobi")
    params = {"P.A": _flat(A), "P.B": _flat(B), "P.C": _flat(C), "P.D": _flat(D), "P.x0": X0}
    result = run_system(system, parameters=params, record=True)
    isolated = run_system(system, parameters=params, record=True,
                          isolation=Isolation(isolate=("all",)))
    assert np.array_equal(np.array([list(y) for y in isolated.recording.signal("P.y")]),
                          np.array([list(y) for y in result.recording.signal("P.y")]))
    got = np.array([list(y) for y in result.recording.signal("P.y")])

    # the bare loop: the same FMU through fmpy, u(t) = [sin t, cos 2t] held over each step
    # (what the master's Jacobi step gives: W's outputs at t)
    vr = {x.name: x.value_reference for x in d.variables}
    fmu = FMU3Slave(guid=d.guid, unzipDirectory=extract(str(ss), unzipdir=str(tmp_path / "bare")),
                    modelIdentifier=d.model_identifier, instanceName="bare")
    fmu.instantiate()
    for name, values in (("A", A), ("B", B), ("C", C), ("D", D), ("x0", [X0])):
        fmu.setFloat64([vr[name]], _flat(values))
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    fmu.setFloat64([vr["u"]], [math.sin(0.0), math.cos(0.0)])
    ref = [fmu.getFloat64([vr["y"]], nValues=2)]
    for k in range(n_steps):  # Jacobi: the step from t uses u(t); y read at its end
        t = k * h
        fmu.setFloat64([vr["u"]], [math.sin(t), math.cos(2.0 * t)])
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        ref.append(fmu.getFloat64([vr["y"]], nValues=2))
    fmu.terminate()
    fmu.freeInstance()
    ref = np.array(ref)
    assert got.shape == (n_steps + 1, 2)
    assert_allclose(got, ref, rtol=0, atol=1e-12)
    assert np.abs(ref).max() > 0.1  # a signal, not zeros
    assert list(result.final["P.x"]) != X0  # the states moved


def test_array_shapes_must_match(fmu_dir):
    ss3, wave = state_space_fmu(fmu_dir, inputs=3), wave_fmu(fmu_dir)
    system = System("ss", "ss", (Component("W", str(wave)), Component("P", str(ss3))),
                    (Connection(v("W", "w"), v("P", "u")),), (), stop_time=0.02, step_size=0.01)
    with pytest.raises(SystemStructureError) as info:
        run_system(system)
    assert "P.u: shape mismatch: W.w is of shape 2, P.u is of shape 3" in str(info.value)


def test_array_parameter_of_the_wrong_length_is_bad_input(fmu_dir):
    ss, wave = state_space_fmu(fmu_dir), wave_fmu(fmu_dir)
    system = System("ss", "ss", (Component("W", str(wave)), Component("P", str(ss))),
                    (Connection(v("W", "w"), v("P", "u")),), (), stop_time=0.02, step_size=0.01)
    with pytest.raises(SystemStructureError) as info:
        run_system(system, parameters={"P.x0": [1.0, 2.0]})
    assert "P.x0: 2 values for an array of shape 3 (3 values)" in str(info.value)


# -- termination, clocks ----------------------------------------------------------------------

def test_terminate_request_ends_the_run_at_the_last_successful_time(fmu_dir):
    stopper = build_fmu(CModel("stopper3", (CVar("y", "Float64", "output", start=0.0),),
                               step="if (t + h > 0.25 + 1e-12) { *term = fmi3True; "
                                    "c->time = 0.25; *last = 0.25; return fmi3OK; } V(y) = t + h;",
                               dependencies={"y": []}, fmi_version=3), fmu_dir)
    system = System("t", "t", (Component("S", str(stopper)),), (), (), stop_time=1.0,
                    step_size=0.1)
    r = run_system(system)
    assert r.stop_reason == "terminated" and r.end_time == pytest.approx(0.25, abs=1e-9)
    assert r.n_steps == 3


def test_clocked_fmus_are_refused_with_a_clear_error(fmu_dir, tmp_path, capsys):
    clocked = build_fmu(CModel("clocked", (CVar("tick", "Clock", "input"),
                                           CVar("y", "Float64", "output", start=0.0)),
                               dependencies={"y": []}, fmi_version=3), fmu_dir)
    with pytest.raises(FMUError) as info:
        describe_fmu(clocked, component="Q")
    assert "clocks are not supported" in str(info.value) and "tick" in str(info.value)
    assert info.value.exit_status == 2 and info.value.component == "Q"


# -- the recording of every type ------------------------------------------------------------

def test_extremes_round_trip_exactly_through_connection_and_recording(fmu_dir, tmp_path):
    """Float32 and 64-bit integer extremes, Binary (base64) and arrays (JSON arrays), at
    the default rounding of Reals (12 digits, which Float32 values are exempt from)."""
    import base64
    import json

    from mcap.reader import make_reader

    from walkassist.cosim.observer.mcap_log import McapObserver
    from walkassist.recording.format import parse_schema
    from walkassist.recording.reader import load_run

    families = ("float", "signed", "unsigned", "binary")
    pairs = {f: family_pair(f, fmu_dir) for f in families}
    comps, conns, params = [], [], {}
    for f, (src, sink) in pairs.items():
        comps += [Component(f"S{f}", str(src)), Component(f"K{f}", str(sink))]
        for n, _, value in FAMILIES[f]:
            conns.append(Connection(v(f"S{f}", f"y_{n}"), v(f"K{f}", f"u_{n}")))
            params[f"S{f}.p_{n}"] = value
    ss, wave = state_space_fmu(fmu_dir), wave_fmu(fmu_dir)
    comps += [Component("W", str(wave)), Component("P", str(ss))]
    conns.append(Connection(v("W", "w"), v("P", "u")))
    params |= {"P.A": _flat(A), "P.B": _flat(B), "P.C": _flat(C), "P.D": _flat(D), "P.x0": X0}
    system = System("x", "x", tuple(comps), tuple(conns), (), stop_time=0.05, step_size=0.01)
    out = tmp_path / "extremes.mcap"
    result = run_system(system, parameters=params, observers=[McapObserver(out)], record=True)

    run = load_run(out, components=None, required=())
    for f in families:
        for n, t, value in FAMILIES[f]:
            col = run[f"K{f}.z_{n}"]
            if t == "Binary":
                assert [base64.b64decode(x) for x in col] == [value] * len(col)
            elif t == "Float64":  # Reals at 12 significant digits (the default)
                assert_allclose(col, value, rtol=5e-12, atol=0)
            else:  # Float32 and every integer exact
                assert all(x == value for x in col), (n, col)
                assert type(col[-1].item())(value) == value
    assert run["Kunsigned.z_u64"].dtype == np.uint64
    assert run["Ksigned.z_i64_lo"].dtype == np.int64
    recorded_y = run["P.y"]
    assert recorded_y.shape == (6, 2)
    assert_allclose(recorded_y, np.array([list(y) for y in result.recording.signal("P.y")]),
                    rtol=5e-12)

    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
        by_id = {s.id: s for s in summary.schemas.values()}
        schemas = {c.topic: parse_schema(by_id[c.schema_id].data)
                   for c in summary.channels.values()}
    props = schemas["/Kunsigned"]["properties"]
    assert props["z_u64"] == {**props["z_u64"], "type": "integer", "minimum": 0,
                              "maximum": 2**64 - 1, "x-fmi-type": "UInt64"}
    assert schemas["/Ksigned"]["properties"]["z_i64_lo"]["minimum"] == -2**63
    assert schemas["/Kbinary"]["properties"]["z_bin"]["contentEncoding"] == "base64"
    y = schemas["/P"]["properties"]["y"]
    assert (y["type"], y["items"]["type"], y["minItems"], y["maxItems"], y["x-shape"]) == \
        ("array", "number", 2, 2, [2])
    # the text itself: a Float32 and a UInt64 extreme written exactly
    with open(out, "rb") as fh:
        last = {}
        for _s, channel, message in make_reader(fh).iter_messages(topics=["/Kfloat",
                                                                         "/Kunsigned"]):
            last[channel.topic] = json.loads(message.data)
    assert last["/Kfloat"]["z_f32_third"] == f32(1 / 3)
    assert last["/Kunsigned"]["z_u64"] == 2**64 - 1
