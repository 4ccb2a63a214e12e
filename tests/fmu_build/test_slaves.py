"""The FMUs through fmpy: same numbers as the plain models, bad input refused, state."""

from __future__ import annotations

from fmu_support import fmu_paths, fmu_run  # noqa: F401  (fixtures)

import math

import pytest
from fmpy.fmi1 import FMICallException

from walkassist.models.human import paper, speed
from walkassist.models.slope import LogisticSlope
from walkassist.models.walker import dynamics
from walkassist.models.walker.dynamics import WalkerModel, WalkerParameters

WALKER_OUT = ("x", "y", "theta", "v", "omega", "E_dissipated", "E_injected")


def _inputs(t):
    """Varied inputs at time t: force ripple and alternating gains (some driving)."""
    return (12.0 + 3.0 * math.sin(3.0 * t), 0.04 + 0.02 * math.sin(1.1 * t),
            0.03 - 0.05 * math.cos(0.7 * t))


@pytest.mark.parametrize("model", list(WalkerModel))
@pytest.mark.parametrize("h", [0.01, 0.1])
def test_walker_fmu_matches_plain_model(fmu_paths, fmu_run, h, model):
    run = fmu_run(fmu_paths["walker"]).init(slope_type=1, tau_max=2.0, v_start=0.8,
                                            model=model.value)
    params = WalkerParameters(tau_max=2.0, model=model)
    slope = LogisticSlope(0.2, 2.0, 3.0)
    state = (0.0, 0.0, math.pi / 2, 0.8, 0.0, 0.0, 0.0)
    for k in range(int(round(3.0 / h))):
        F, K_r, K_l = _inputs(k * h)
        run.set(F=F, K_r=K_r, K_l=K_l)
        w = dynamics.wheel_outputs(state, K_r, K_l, params, slope)
        assert run.get("tau_r", "tau_l") == pytest.approx([w.tau_r, w.tau_l], abs=1e-9)
        run.step(h)
        state = dynamics.integrate(state, h, F, K_r, K_l, params, slope)
        assert run.get(*WALKER_OUT) == pytest.approx(list(state), abs=1e-9)
    w = dynamics.wheel_outputs(state, K_r, K_l, params, slope)
    got = run.get("z", "alpha", "wheel_speed_r", "wheel_speed_l", "F_g", "P_brake")
    assert got == pytest.approx([w.z, w.alpha, w.wheel_speed_r, w.wheel_speed_l, w.F_g,
                                 w.power_r + w.power_l], abs=1e-9)
    assert math.hypot(state[0], state[1]) > 1.0 and abs(state[2] - math.pi / 2) > 0.01  # walked, turned


def test_human_paper_fmu_matches_the_formula(fmu_paths, fmu_run):
    run = fmu_run(fmu_paths["human_paper"]).init(f_m=16.0)
    assert run.get("F") == pytest.approx(16.0, abs=1e-12)
    for _ in range(70):
        run.step(0.1)
        assert run.get("F") == pytest.approx(paper.paper_force(run.time, 16.0, 0.2, 0.25),
                                             abs=1e-9)


def test_human_speed_fmu_matches_plain_model(fmu_paths, fmu_run):
    p = speed.SpeedUserParameters(v_ref=1.2, F_max=30.0)
    run = fmu_run(fmu_paths["human_speed"]).init(v_ref=1.2, F_max=30.0)
    state = speed.initial_state(p)
    for k in range(300):
        v = 1.2 + 0.5 * math.sin(0.05 * k)
        run.set(v=v)
        run.step(0.01)
        state = speed.integrate(state, 0.01, v, p)
        assert run.get("q", "F") == pytest.approx(list(state), abs=1e-9)


@pytest.mark.parametrize("name, value", [("m", 0.0), ("m", -3.0), ("r", 0.0), ("b", -0.1),
                                         ("tau_max", -1.0), ("I33", float("nan"))])
def test_non_physical_parameter_is_an_fmi_error_naming_it(fmu_paths, fmu_run, name, value):
    run = fmu_run(fmu_paths["walker"])
    run.fmu.setupExperiment(startTime=0.0)
    run.fmu.enterInitializationMode()
    with pytest.raises(FMICallException) as info:
        run.set(**{name: value})
    assert info.value.status >= 3  # fmi2Error or fmi2Fatal
    assert any(f"walker.{name}:" in msg for status, msg in run.log if status >= 3), run.log


@pytest.mark.parametrize("fmu, name", [("walker", "F"), ("walker", "K_r"),
                                       ("human_speed", "v")])
def test_nan_input_is_an_fmi_error_naming_it_and_no_nan_output(fmu_paths, fmu_run, fmu, name):
    run = fmu_run(fmu_paths[fmu]).init()
    run.step(0.01)
    with pytest.raises(FMICallException):
        run.set(**{name: float("nan")})
    assert any(f"{fmu}.{name}:" in msg and "not finite" in msg for _, msg in run.log), run.log
    outputs = [v.name for v in run.md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    assert all(math.isfinite(x) for x in [run.get(n) for n in outputs])


def test_bad_slope_table_is_an_error_naming_it(fmu_paths, fmu_run):
    run = fmu_run(fmu_paths["walker"])
    run.fmu.setupExperiment(startTime=0.0)
    run.fmu.enterInitializationMode()
    run.set(slope_type=2, slope_table="0 0; 1")
    with pytest.raises(FMICallException):
        run.fmu.exitInitializationMode()
    assert any("slope_table" in msg for _, msg in run.log), run.log


def test_walker_state_save_and_restore(fmu_paths, fmu_run):
    run = fmu_run(fmu_paths["walker"]).init(slope_type=1)
    run.set(F=14.0, K_r=0.05, K_l=0.02)
    run.step(0.5)
    saved = run.fmu.getFMUstate()
    t = run.time
    run.step(0.3)
    run.set(F=20.0, K_r=0.0)
    run.step(0.3)
    after = run.get(*WALKER_OUT, "tau_r")
    run.fmu.setFMUstate(saved)
    run.time = t
    assert run.get("K_r") == 0.05
    run.step(0.3)
    run.set(F=20.0, K_r=0.0)
    run.step(0.3)
    assert run.get(*WALKER_OUT, "tau_r") == after  # bit-identical
    # serialised (JSON inside the bytes) and back: the same again
    assert run.md.coSimulation.canSerializeFMUstate
    restored = run.fmu.deSerializeFMUstate(run.fmu.serializeFMUstate(saved))
    run.fmu.setFMUstate(restored)
    run.time = t
    run.step(0.3)
    run.set(F=20.0, K_r=0.0)
    run.step(0.3)
    assert run.get(*WALKER_OUT, "tau_r") == after
    run.fmu.freeFMUstate(saved)
    run.fmu.freeFMUstate(restored)


def test_human_speed_fmu_responds_to_the_walker_speed_as_documented(fmu_paths, fmu_run):
    p = speed.SpeedUserParameters()
    run = fmu_run(fmu_paths["human_speed"]).init()
    q0, F0 = run.get("q", "F")
    assert (q0, F0) == pytest.approx(speed.initial_state(p), abs=1e-12)
    run.set(v=0.97)  # 3 cm/s too slow: the push grows along the closed form
    for k in range(1, 51):
        run.step(0.02)
        assert run.get("q", "F") == pytest.approx(
            speed.response_constant_error(0.02 * k, q0, F0, 0.03, p), abs=1e-8)
    forces = []
    for k in range(800):  # wild speeds: the push stays in [0, F_max]
        run.set(v=3.0 if (k // 200) % 2 == 0 else -1.0)
        run.step(0.01)
        forces.append(run.get("F"))
    assert min(forces) >= 0.0 and max(forces) <= p.F_max
    assert min(forces) < 1e-2 and max(forces) > p.F_max - 1e-2  # saturated both ways


@pytest.mark.parametrize("fmu, inputs", [("human_paper", {}), ("human_speed", {"v": 0.8})])
def test_human_state_save_and_restore(fmu_paths, fmu_run, fmu, inputs):
    run = fmu_run(fmu_paths[fmu]).init()
    assert run.md.coSimulation.canGetAndSetFMUstate
    run.set(**inputs)
    run.step(0.7)
    saved, t, at_save = run.fmu.getFMUstate(), run.time, run.get("F")
    run.step(0.4)
    after = run.get("F")
    assert after != at_save
    run.fmu.setFMUstate(saved)
    assert run.get("F") == at_save
    run.time = t
    run.step(0.4)
    assert run.get("F") == after
    run.fmu.freeFMUstate(saved)


def test_a_step_that_would_overflow_fails_and_keeps_the_last_good_outputs(fmu_paths, fmu_run):
    run = fmu_run(fmu_paths["walker"]).init(tau_max=1e308)
    run.step(0.01)
    good = run.get(*WALKER_OUT)
    run.set(K_r=-1e300, K_l=-1e300)  # finite and accepted, but the motors run away
    with pytest.raises(FMICallException):
        run.step(0.1)
    assert any("NonFiniteValueError('walker." in msg and "became" in msg
               for _, msg in run.log), run.log
    assert run.get(*WALKER_OUT) == good


@pytest.mark.parametrize("fmu", ["walker", "controller"])
def test_an_unknown_walker_model_is_an_error_naming_it(fmu_paths, fmu_run, fmu):
    run = fmu_run(fmu_paths[fmu])
    with pytest.raises(FMICallException):
        run.init(model="newton")
    assert any("model = 'newton'" in msg for _, msg in run.log), run.log
