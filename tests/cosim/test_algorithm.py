"""cosim/algorithm.py: coupling order, convergence order, multirate, algebraic loops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.linalg import expm

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import coupled_linear_system, linear_model, fmu_dir, linear_fmus  # noqa: F401 (fixtures)
from walkassist.cosim import run_system
from walkassist.cosim.algorithm import plan_coupling
from walkassist.cosim.fmi.description import describe_fmu
from walkassist.cosim.ssp.system import Component, Connection, ParameterValue, System, VariableId

V = VariableId
EXACT_MATRIX = np.array([[-1.0, 2.0], [1.0, -3.0]])


def _coupling_error(linear_fmus, algorithm, h):
    system = coupled_linear_system(*linear_fmus, step_size=h, algorithm=algorithm)
    r = run_system(system)
    exact = expm(EXACT_MATRIX * 1.0) @ np.array([1.0, 0.0])
    got = np.array([r.final["A.y"], r.final["B.y"]])
    assert r.end_time == pytest.approx(1.0)
    return float(np.max(np.abs(got - exact)))


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_coupling_error_falls_at_first_order(linear_fmus, algorithm):
    # Each FMU integrates exactly with its input held over the step: what remains is
    # the coupling error, first order in h for both zero-order-hold algorithms.
    steps = [0.1, 0.05, 0.025, 0.0125]
    errors = [_coupling_error(linear_fmus, algorithm, h) for h in steps]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 1)]
    assert all(e > 0 for e in errors)
    assert_allclose(orders, 1.0, atol=0.12)


@pytest.fixture(scope="module")
def gain_fmu(fmu_dir):
    # y = k u: direct feedthrough, declared.
    return build_fmu(CModel("gain", (CVar("k", causality="parameter", start=3.0),
                                     CVar("u", causality="input", start=0.0),
                                     CVar("y", causality="output")),
                            calc="V(y) = V(k) * V(u);", dependencies={"y": ["u"]}), fmu_dir)


@pytest.fixture(scope="module")
def ramp_fmu(fmu_dir):
    # y = t at the end of each step, no inputs.
    return build_fmu(CModel("ramp", (CVar("y", causality="output", start=0.0),),
                            step="V(y) = t + h;", dependencies={"y": []}), fmu_dir)


def test_gauss_seidel_order_follows_declared_feedthrough(gain_fmu, ramp_fmu):
    # The gain is listed first but depends directly on the ramp: it must step after it,
    # so at every communication point its output is 3 * t exactly.
    system = System("chain", "chain", (Component("G", str(gain_fmu)), Component("R", str(ramp_fmu))),
                    (Connection(V("R", "y"), V("G", "u")),), stop_time=0.5, step_size=0.1)
    plan = plan_coupling(system, {c.name: describe_fmu(c.source) for c in system.components})
    assert plan.order == ("R", "G") and plan.loops == ()
    r = run_system(system, record=True)
    assert_allclose(r.recording.signal("G.y")[1:], 3 * r.recording.time[1:], atol=1e-12)
    # Jacobi: the gain sees the ramp one step late.
    rj = run_system(system, algorithm="jacobi", record=True)
    assert_allclose(rj.recording.signal("G.y")[1:], 3 * (rj.recording.time[1:] - 0.1), atol=1e-12)


@pytest.mark.parametrize("first", ["G", "R"])
def test_jacobi_reads_the_outputs_of_the_step_before_in_any_order(gain_fmu, ramp_fmu, first):
    # Jacobi steps in the system's order, but every slave reads the outputs of t_n:
    # listed first or second, the gain sees the ramp one step late.
    comps = {"G": Component("G", str(gain_fmu)), "R": Component("R", str(ramp_fmu))}
    order = (first, "R" if first == "G" else "G")
    system = System("chain", "chain", tuple(comps[n] for n in order),
                    (Connection(V("R", "y"), V("G", "u")),), stop_time=0.5, step_size=0.1)
    rj = run_system(system, algorithm="jacobi", record=True)
    assert_allclose(rj.recording.signal("G.y")[1:], 3 * (rj.recording.time[1:] - 0.1),
                    atol=1e-12)


def test_multirate_component_steps_every_multiple(linear_fmus, ramp_fmu):
    system = System("mr", "mr", (Component("R", str(ramp_fmu), step_multiple=5),),
                    stop_time=1.0, step_size=0.02)
    r = run_system(system, record=True)
    y = r.recording.signal("R.y")
    # R holds its output between its own steps of 0.1 s.
    assert_allclose(y[1:6], 0.1, atol=1e-12)
    assert_allclose(y[-1], 1.0, atol=1e-12)
    assert len(np.unique(np.round(y, 9))) == 11


def _loop_system(fmu_dir, *, can_state):
    # Two feedthrough gains in a loop around a lag: y1 = 0.5 (r + y2), y2 = 0.5 y1.
    g = build_fmu(CModel(f"sum{int(can_state)}", (CVar("r", causality="parameter", start=1.0),
                                                    CVar("u", causality="input", start=0.0),
                                                    CVar("y", causality="output")),
                         calc="V(y) = 0.5 * (V(r) + V(u));", dependencies={"y": ["u"]},
                         can_get_set_state=can_state), fmu_dir)
    k = build_fmu(CModel(f"half{int(can_state)}", (CVar("u", causality="input", start=0.0),
                                                     CVar("y", causality="output")),
                         calc="V(y) = 0.5 * V(u);", dependencies={"y": ["u"]},
                         can_get_set_state=can_state), fmu_dir)
    return System("loop", "loop", (Component("S", str(g)), Component("H", str(k))),
                  (Connection(V("S", "y"), V("H", "u")), Connection(V("H", "y"), V("S", "u"))),
                  stop_time=0.1, step_size=0.01)


def test_algebraic_loop_is_detected_and_iterated(fmu_dir):
    system = _loop_system(fmu_dir, can_state=True)
    plan = plan_coupling(system, {c.name: describe_fmu(c.source) for c in system.components})
    assert plan.loops == (("S", "H"),) and plan.iterate
    r = run_system(system, record=True)
    assert any("algebraic loop S -> H -> S" in w and "iterated" in w for w in r.warnings)
    # fixed point: y1 = 0.5 (1 + 0.5 y1) -> y1 = 2/3, reached within the first step
    assert_allclose(r.recording.signal("S.y")[1], 2 / 3, atol=1e-8)
    assert_allclose(r.recording.signal("H.y")[1], 1 / 3, atol=1e-8)


def test_algebraic_loop_without_state_is_reported_not_iterated(fmu_dir):
    system = _loop_system(fmu_dir, can_state=False)
    r = run_system(system, record=True)
    assert any("algebraic loop" in w and "not iterated" in w for w in r.warnings)
    # broken with a one-step delay: the first step is off the fixed point
    assert abs(r.recording.signal("S.y")[1] - 2 / 3) > 1e-3


def test_undeclared_dependencies_are_a_possible_loop(fmu_dir):
    a = build_fmu(linear_model("undeclared_a", dependencies=None), fmu_dir)
    b = build_fmu(linear_model("undeclared_b", dependencies=None), fmu_dir)
    system = coupled_linear_system(a, b)
    plan = plan_coupling(system, {c.name: describe_fmu(c.source) for c in system.components})
    assert plan.loops == () and plan.undeclared_loops == (("A", "B"),)
    assert plan.order == ("A", "B")


def test_possible_loop_is_logged_not_warned(fmu_dir):
    from walkassist.cosim import Observer

    class Events(Observer):
        def __init__(self):
            self.events = []

        def event_logged(self, time_ns, level, source, message):
            self.events.append((level, source, message))

    a = build_fmu(linear_model("undeclared_c", dependencies=None), fmu_dir)
    b = build_fmu(linear_model("undeclared_d", dependencies=None), fmu_dir)
    ev = Events()
    r = run_system(coupled_linear_system(a, b), observers=[ev])
    assert r.warnings == ()
    assert (2, "master", "possible algebraic loop A -> B -> A: FMUs declare no output "
            "dependencies; broken by the Gauss-Seidel order") in ev.events


@pytest.mark.parametrize("can_state", [True, False])
def test_the_recording_says_how_the_loop_was_run(fmu_dir, tmp_path, can_state):
    """The provenance records the loop and whether it was iterated, and a multirate
    component's step multiple."""
    import dataclasses
    import json

    from mcap.reader import make_reader

    from walkassist.cosim.observer.mcap_log import McapObserver

    system = _loop_system(fmu_dir, can_state=can_state)
    system = dataclasses.replace(system, components=(
        system.components[0], dataclasses.replace(system.components[1], step_multiple=2)))
    path = tmp_path / "loop.mcap"
    run_system(system, observers=(McapObserver(path),))
    with open(path, "rb") as f:
        prov = {m.name: m.metadata for m in make_reader(f).iter_metadata()}[
            "walkassist.provenance"]
    assert json.loads(prov["algebraic_loops"]) == {"loops": [["S", "H"]],
                                                   "iterated": can_state}
    assert json.loads(prov["step_multiples"]) == {"S": 1, "H": 2}
