"""cosim/algorithm.py: coupling order, convergence order, multirate, algebraic loops."""

from __future__ import annotations

import json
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
from walkassist.cosim.ssp.writer import write_ssd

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


def _stiff_loop_system(fmu_dir, stop_time=0.5):
    # A loop whose gain around is -2: y_A = x - 2 u_A (x a lag, x' = 1 - x), y_B = u_B,
    # u_A = y_B, u_B = y_A. Its solution is u_A = x / 3; the fixed-point iteration
    # u <- x - 2 u moves away from it by a factor 2 per pass.
    a = build_fmu(CModel("loop_gain", (CVar("u", causality="input", start=0.0),
                                       CVar("x", causality="output", start=0.0),
                                       CVar("y", causality="output")),
                         step="V(x) += h * (1.0 - V(x));", calc="V(y) = V(x) - 2.0 * V(u);",
                         dependencies={"y": ["u"], "x": []}), fmu_dir)
    b = build_fmu(CModel("loop_echo", (CVar("u", causality="input", start=0.0),
                                       CVar("y", causality="output")),
                         calc="V(y) = V(u);", dependencies={"y": ["u"]}), fmu_dir)
    return System("stiff-loop", "stiff-loop", (Component("A", str(a)), Component("B", str(b))),
                  (Connection(V("A", "y"), V("B", "u")), Connection(V("B", "y"), V("A", "u"))),
                  stop_time=stop_time, step_size=0.05)


def test_newton_solves_a_loop_the_fixed_point_iteration_cannot(fmu_dir):
    system = _stiff_loop_system(fmu_dir)
    fixed = run_system(system, record=True)
    loop = fixed.loop
    assert loop["solver"] == "fixed-point" and loop["steps"] == 10
    assert loop["unconverged_steps"] == 10 and loop["max_residual"] > 1.0
    assert any("algebraic loop (fixed-point): 10 of 10 steps did not converge" in w
               for w in fixed.warnings)
    newton = run_system(system, record=True, loop_solver="newton")
    loop = newton.loop
    assert loop["solver"] == "newton" and loop["steps"] == 10
    assert loop["unconverged_steps"] == 0 and loop["max_residual"] <= 1e-10
    # linear: one Newton step (two where the finite-difference Jacobian's rounding
    # leaves more than 1e-10) and the check; 2 coupled inputs make each Jacobian 2 passes
    assert 20 <= loop["iterations"] <= 30
    assert loop["evaluations"] == loop["iterations"] + 2 * (loop["iterations"] - 10)
    rec = newton.recording
    x, ua, ya, yb = (rec.signal(n)[1:] for n in ("A.x", "A.u", "A.y", "B.y"))
    assert_allclose(ua, x / 3, rtol=1e-9)         # the loop's solution
    assert_allclose(ua, yb, rtol=1e-9)            # and its equations hold
    assert_allclose(ya, x - 2 * ua, rtol=1e-9)
    assert_allclose(x, 1 - 0.95 ** np.arange(1, 11), rtol=1e-12)  # the lag: Euler
    assert not any("did not converge" in w for w in newton.warnings)
    # where the fixed point converges, Newton finds the same values
    plain = _loop_system(fmu_dir, can_state=True)
    a, b = run_system(plain, record=True), run_system(plain, record=True, loop_solver="newton")
    assert_allclose(b.recording.signal("S.y"), a.recording.signal("S.y"), rtol=1e-9)
    assert a.loop["unconverged_steps"] == b.loop["unconverged_steps"] == 0


def test_the_loop_solver_from_the_command_line(fmu_dir, tmp_path, capsys):
    from walkassist import cli
    path = tmp_path / "loop.ssd"
    write_ssd(_stiff_loop_system(fmu_dir), path)
    assert cli.main(["run", str(path), "--no-log", "--loop-solver", "newton", "--json"]) == 0
    loop = json.loads(capsys.readouterr().out)["loop"]
    assert loop["solver"] == "newton" and loop["unconverged_steps"] == 0
    assert cli.main(["run", str(path), "--no-log"]) == 0
    out = capsys.readouterr().out
    assert ("algebraic loop (fixed-point): 200 iterations, 200 FMU passes over 10 steps"
            in out and "10 steps NOT converged" in out)
    with pytest.raises(SystemExit) as err:
        cli.main(["run", str(path), "--no-log", "--loop-solver", "secant"])
    assert err.value.code == 2 and "invalid choice: 'secant'" in capsys.readouterr().err
