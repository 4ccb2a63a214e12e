"""cosim/fmi/model_exchange.py and solvers.py: Model Exchange FMUs integrated by the master.

C models equivalent to the Reference FMUs (tests/support/me_models.py: Dahlquist,
VanDerPol, BouncingBall with state events, Stair with time events, FMI 2.0 and 3.0; an
FMI 3.0 StateSpace with arrays), each an SSP component with
``implementation="ModelExchange"``, against fmpy's own Model Exchange simulation
(``simulate_fmu(fmi_type="ModelExchange", solver="CVode")``) at the communication points
away from events, and against the analytic solution where there is one.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import fmpy
import numpy as np
import pytest

import me_models
from cfmu import CModel, CVar, build_fmu
from walkassist.cosim import run_system
from walkassist.cosim.api import Interfaces
from walkassist.cosim.fmi.description import Implementation, describe_fmu
from walkassist.cosim.fmi.importer import load_slave
from walkassist.cosim.fmi.solvers import Method, SolverSpec
from walkassist.cosim.isolation.master import Isolation
from walkassist.cosim.ssp.reader import read_system
from walkassist.cosim.ssp.system import Component, Connection, System, VariableId
from walkassist.cosim.ssp.writer import write_ssd
from walkassist.errors import ConfigurationError, FMUError, SystemStructureError
from walkassist.recording.reader import load_run

STOP, STEP = 3.0, 0.1
CASES = [(name, v) for name, (_, versions) in me_models.MODELS.items() for v in versions]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("me_fmus")
    return {(name, v): build_fmu(me_models.MODELS[name][0](fmi_version=v), out)
            for name, v in CASES}


def _ssp_system(tmp_path, fmu, name, implementation="ModelExchange", *, solver=None,
                stop=STOP, step=STEP):
    """The FMU as the one component of an SSD written with its ``implementation``
    attribute (and ``<wa:Solver/>``), read back."""
    comp = Component(name, str(fmu), implementation=Implementation(implementation),
                     solver=solver)
    path = tmp_path / f"{name}.ssd"
    write_ssd(System(name, str(path), (comp,), stop_time=stop, step_size=step), path)
    return read_system(path)


def _run(system, **kw):
    res = run_system(system, record=True, **kw)
    assert res.stop_reason == "stop_time"
    return res.recording


def _fmpy(fmu, stop=STOP, **kw):
    return fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode",
                             stop_time=stop, output_interval=STEP, **kw)


def _away_from_events(ref, times):
    """The communication points ``times`` at which fmpy's result has one row (fmpy
    records an event's instant twice: before and after), at least 1e-6 s from an event;
    with the row of each."""
    t = ref["time"]
    events = t[1:][np.diff(t) == 0]
    rows = []
    for k, tk in enumerate(times):
        match = np.flatnonzero(np.abs(t - tk) < 1e-9)
        if len(match) == 1 and not np.any(np.abs(events - tk) < 1e-6):
            rows.append((k, int(match[0])))
    return rows


@pytest.mark.parametrize("name,fmi_version", CASES)
def test_model_exchange_matches_fmpy_at_the_communication_points(name, fmi_version, fmus,
                                                                 tmp_path):
    fmu = fmus[name, fmi_version]
    rec = _run(_ssp_system(tmp_path, fmu, name))
    ref = _fmpy(fmu)
    outputs = [v.name for v in describe_fmu(fmu).by_causality("output")]
    rows = _away_from_events(ref, rec.time)
    assert len(rows) >= 25  # of the 31 points
    for out in outputs:
        mine = np.asarray(rec.signal(f"{name}.{out}"), dtype=float).reshape(len(rec.time), -1)
        theirs = np.asarray(ref[out], dtype=float).reshape(len(ref), -1)
        scale = np.max(np.abs(theirs))
        for k, j in rows:
            np.testing.assert_allclose(mine[k], theirs[j], rtol=1e-4, atol=1e-4 * scale,
                                       err_msg=f"{name}.{out} at t = {rec.time[k]:.2f} s")


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_dahlquist_is_exp_of_minus_kt_and_the_interface_is_the_ssps(fmi_version, fmus,
                                                                     tmp_path):
    fmu = fmus["dahlquist", fmi_version]
    me = _run(_ssp_system(tmp_path, fmu, "dahlquist"))
    x = np.asarray(me.signal("dahlquist.x"))
    np.testing.assert_allclose(x, np.exp(-np.asarray(me.time)), rtol=1e-4)
    assert x[1] == pytest.approx(math.exp(-0.1), rel=1e-5)  # 0.904837, not Euler's 0.9
    # "any" (the default) and "CoSimulation": the FMU's own co-simulation, one explicit
    # Euler step per communication step: x(0.1) = 1 - k h
    for impl in ("any", "CoSimulation"):
        cs = _run(_ssp_system(tmp_path, fmu, "dahlquist", impl))
        assert cs.signal("dahlquist.x")[1] == pytest.approx(0.9, rel=1e-12)
    # --implementation over the SSD's attribute
    cs = _run(_ssp_system(tmp_path, fmu, "dahlquist"),
              interfaces=Interfaces.from_options(implementation=["dahlquist=cs"]))
    assert cs.signal("dahlquist.x")[1] == pytest.approx(0.9, rel=1e-12)


def test_the_tolerance_is_the_components(fmus, tmp_path):
    fmu = fmus["dahlquist", 2]
    exact = np.exp(-np.arange(31) * STEP)
    errors = {}
    for rtol in (1e-4, 1e-9):
        spec = SolverSpec(Method.CVODE, rtol=rtol)
        rec = _run(_ssp_system(tmp_path, fmu, "dahlquist", solver=spec))
        errors[rtol] = np.max(np.abs(np.asarray(rec.signal("dahlquist.x")) - exact) / exact)
    assert errors[1e-9] < 1e-7 < errors[1e-4]
    # the same through --solver, over the SSD's
    rec = _run(_ssp_system(tmp_path, fmu, "dahlquist", solver=SolverSpec(rtol=1e-4)),
               interfaces=Interfaces.from_options(solver=["dahlquist=cvode:rtol=1e-9"]))
    err = np.max(np.abs(np.asarray(rec.signal("dahlquist.x")) - exact) / exact)
    assert err == errors[1e-9]


def test_fixed_step_euler_is_explicit_euler(fmus, tmp_path):
    fmu = fmus["dahlquist", 3]
    spec = SolverSpec(Method.EULER, step=0.025)
    rec = _run(_ssp_system(tmp_path, fmu, "dahlquist", solver=spec))
    n = np.arange(len(rec.time)) * 4  # four Euler steps per communication step
    np.testing.assert_allclose(rec.signal("dahlquist.x"), (1 - 0.025) ** n, rtol=1e-12)


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_bouncing_ball_state_events_are_located(fmi_version, fmus, tmp_path):
    g, e = 9.81, 0.7
    rec = _run(_ssp_system(tmp_path, fmus["bouncing_ball", fmi_version], "bouncing_ball"))
    t = np.asarray(rec.time)
    h = np.asarray(rec.signal("bouncing_ball.h"))
    v = np.asarray(rec.signal("bouncing_ball.v"))
    t1 = math.sqrt(2 / g)            # first impact, from h = 1 m
    v1 = e * g * t1                  # speed after it
    t2 = t1 + 2 * v1 / g             # second impact
    fall, flight = t < t1, (t > t1) & (t < t2)
    np.testing.assert_allclose(h[fall], 1 - g * t[fall] ** 2 / 2, rtol=1e-4, atol=1e-6)
    s = t[flight] - t1
    np.testing.assert_allclose(h[flight], v1 * s - g * s ** 2 / 2, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(v[flight], v1 - g * s, rtol=1e-4, atol=1e-6)
    assert np.all(h >= -1e-9)       # the ball never goes through the floor


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_stair_counts_its_time_events_at_the_communication_points(fmi_version, fmus, tmp_path):
    rec = _run(_ssp_system(tmp_path, fmus["stair", fmi_version], "stair", stop=12.0))
    t = np.asarray(rec.time)
    expected = np.minimum(1 + np.floor(t + 1e-9), 10)
    np.testing.assert_array_equal(rec.signal("stair.counter"), expected)


def test_state_space_with_arrays_is_the_step_response(fmus, tmp_path):
    # at fmpy's tolerance (rtol 1e-5, atol 1e-5) the first points are off by 1.6e-5 from
    # y ~ 0.005: tighter, the exact response
    rec = _run(_ssp_system(tmp_path, fmus["state_space", 3], "state_space",
                           solver=SolverSpec(rtol=1e-9)))
    t = np.asarray(rec.time)
    y = np.asarray(rec.signal("state_space.y"), dtype=float).reshape(-1)
    np.testing.assert_allclose(y, 0.5 - np.exp(-t) + np.exp(-2 * t) / 2, rtol=1e-6,
                               atol=1e-9)


def _lag(name="lag", fmi_version=2, **kw):
    """x' = (u - x) / tau, an ME FMU with an input."""
    return CModel(name, (CVar("u", causality="input", start=0.0),
                         CVar("x", causality="output", start=0.0), CVar("der_x"),
                         CVar("tau", causality="parameter", start=0.5,
                              variability="tunable")),
                  fmi_version=fmi_version, model_exchange=True, co_simulation=False,
                  states=(("x", "der_x"),), deriv="V(der_x) = (V(u) - V(x)) / V(tau);",
                  dependencies={"x": []}, **kw)


def _mixed_system(tmp_path, *, stop=2.0):
    """CS source (u = sin 2t) -> ME lag -> CS gain (y = 3 x)."""
    source = build_fmu(CModel("source", (CVar("y", causality="output", start=0.0),),
                              step="V(y) = sin(2.0 * (t + h));", dependencies={"y": []}),
                       tmp_path)
    gain = build_fmu(CModel("gain", (CVar("x", causality="input", start=0.0),
                                     CVar("y", causality="output", start=0.0)),
                            calc="V(y) = 3.0 * V(x);", dependencies={"y": ["x"]}), tmp_path)
    lag = build_fmu(_lag(), tmp_path)
    v = VariableId
    return System("mixed", str(tmp_path / "mixed.ssd"),
                  (Component("source", str(source)), Component("lag", str(lag)),
                   Component("gain", str(gain))),
                  (Connection(v("source", "y"), v("lag", "u")),
                   Connection(v("lag", "x"), v("gain", "x"))),
                  stop_time=stop, step_size=0.05)


def _check_lag(rec):
    """The lag's states follow the exact solution of x' = (u - x) / tau for the input it
    held over each step (the value recorded at the step's end), and the gain reads them."""
    t = np.asarray(rec.time)
    u, x = (np.asarray(rec.signal(f"lag.{n}")) for n in ("u", "x"))
    a = np.exp(-np.diff(t) / 0.5)
    np.testing.assert_allclose(x[1:], a * x[:-1] + (1 - a) * u[1:], rtol=1e-6, atol=1e-9)
    assert np.ptp(u) > 1.5  # the input really moved
    np.testing.assert_allclose(rec.signal("gain.y"), 3 * x, rtol=1e-12)


def test_a_system_mixing_a_model_exchange_fmu_and_co_simulation_fmus(tmp_path):
    system = _mixed_system(tmp_path)
    tight = Interfaces.from_options(solver=["lag=cvode:rtol=1e-9"])
    rec = _run(system, interfaces=tight)
    assert describe_fmu(system.components[1].source).implementation \
        is Implementation.MODEL_EXCHANGE  # ME only: "any" picks ME
    _check_lag(rec)
    # isolated, the ME component runs in its worker with the same values
    iso = _run(system, isolation=Isolation(isolate=("lag",)), interfaces=tight)
    for name in ("lag.x", "lag.u", "gain.y"):
        np.testing.assert_array_equal(iso.signal(name), rec.signal(name))


def test_manipulators_events_and_the_recording_work_for_a_model_exchange_fmu(tmp_path):
    ssd = tmp_path / "mixed.ssd"
    write_ssd(_mixed_system(tmp_path, stop=2.0), ssd)
    out = tmp_path / "run.mcap"
    done = subprocess.run([sys.executable, "-m", "walkassist", "run", str(ssd), "--out",
                           str(out), "--manipulate", "override:lag.u=1:start=1",
                           "--at", "1.5:lag.tau=0.25", "--solver", "lag=cvode:rtol=1e-9",
                           "--json"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout)["stop_reason"] == "stop_time"
    run = load_run(out)
    t, x, u = run.time("lag"), run["lag.x"], run["lag.u"]
    assert np.all(u[t > 1.0 + 1e-9] == 1.0) and np.all(u[t < 1.0 - 1e-9] < 1.0)
    # u = 1 from 1 s: x relaxes to 1 with tau = 0.5 s, from 1.5 s with 0.25 s (an event
    # sets the tunable parameter; the FMU takes it in event mode)
    for t0, t1, tau in ((1.0, 1.5, 0.5), (1.5, 2.0, 0.25)):
        k0 = int(np.argmin(np.abs(t - t0)))
        span = (t > t0 + 1e-9) & (t <= t1 + 1e-9)
        np.testing.assert_allclose(x[span], 1 + (x[k0] - 1) * np.exp(-(t[span] - t0) / tau),
                                   rtol=1e-6)


def test_model_exchange_options_are_checked(fmus, tmp_path):
    with pytest.raises(ConfigurationError, match="solver 'rk9' is not one of cvode, euler"):
        Interfaces.from_options(solver=["dahlquist=rk9"])
    with pytest.raises(ConfigurationError, match="rtol=-1"):
        Interfaces.from_options(solver=["dahlquist=cvode:rtol=-1"])
    with pytest.raises(ConfigurationError, match="--implementation 'dahlquist': expected"):
        Interfaces.from_options(implementation=["dahlquist"])
    system = _ssp_system(tmp_path, fmus["dahlquist", 2], "dahlquist")
    with pytest.raises(ConfigurationError, match="no component nope"):
        run_system(system, interfaces=Interfaces.from_options(implementation=["nope=me"]))
    me_only = build_fmu(_lag("lag_only"), tmp_path)
    with pytest.raises(FMUError, match="implementation CoSimulation asked for, but the FMU "
                                       "has ModelExchange only"):
        run_system(_ssp_system(tmp_path, me_only, "lag", "CoSimulation"))
    path = tmp_path / "bad.ssd"
    path.write_text((tmp_path / "lag.ssd").read_text().replace(
        'implementation="CoSimulation"', 'implementation="Magic"'))
    with pytest.raises(SystemStructureError) as err:
        read_system(path)
    assert "component lag: implementation 'Magic' is not one of" in str(err.value)


def test_solver_annotation_round_trips_through_the_ssd(fmus, tmp_path):
    spec = SolverSpec(Method.EULER, step=0.01)
    system = _ssp_system(tmp_path, fmus["van_der_pol", 2], "vdp", solver=spec)
    comp, = system.components
    assert comp.implementation is Implementation.MODEL_EXCHANGE and comp.solver == spec
    assert str(spec) == "euler:step=0.01"
    assert SolverSpec.parse("cvode:rtol=1e-6,max_step=0.05") == SolverSpec(
        Method.CVODE, rtol=1e-6, max_step=0.05)


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_one_model_exchange_slave_by_hand_events_and_a_restored_state(fmi_version, fmus,
                                                                      tmp_path):
    desc = describe_fmu(fmus["bouncing_ball", fmi_version], implementation="ModelExchange")
    assert desc.model_exchange and desc.n_states == 2 and desc.n_event_indicators == 1
    with load_slave("ball", desc, unpack_dir=str(tmp_path / "ball")) as ball:
        ball.enter_initialization(0.0, 3.0)
        ball.exit_initialization()
        block = ball.block(["h", "v"], ball.description.variable("h").fmi_type)

        def run(t0, t1):
            out = []
            for k in range(round((t1 - t0) / STEP)):
                assert ball.do_step(t0 + k * STEP, STEP) is False
                out.append(tuple(block.read()))
            return out

        run(0.0, 0.3)
        saved = ball.get_state()
        first = run(0.3, 1.5)
        events = dict(ball.events)
        assert events["state"] == 2 and events["time"] == 0  # impacts at 0.45 s and 1.08 s
        ball.set_state(saved)
        again = run(0.3, 1.5)
        ball.free_state(saved)
        assert again == first  # the solver restarted from the restored state: same steps
        ball.terminate()
