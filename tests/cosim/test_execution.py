"""cosim/execution.py (+ recorder, manipulator): lifecycle, events, stop signal, cleanup."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import coupled_linear_system, fmu_dir, linear_fmus  # noqa: F401 (fixtures)
from walkassist.cosim import Execution, Observer, Recorder, run_system
from walkassist.cosim.manipulator import ScheduledValues
from walkassist.cosim.ssp.system import Component, Connection, System, VariableId
from walkassist.errors import NonFiniteValueError

V = VariableId


class Log(Observer):
    def __init__(self):
        self.calls = []
        self.closed = 0

    def simulation_initialized(self, view, time_ns):
        self.calls.append(("init", time_ns, dict(view.parameters)))

    def step_complete(self, view, step_size_ns, time_ns):
        self.calls.append(("step", time_ns, step_size_ns))

    def event_logged(self, time_ns, level, source, message):
        self.calls.append(("event", time_ns, source, message))

    def simulation_ended(self, view, time_ns, error):
        self.calls.append(("end", time_ns, error))

    def close(self):
        self.closed += 1


def test_observers_see_the_lifecycle_in_order(linear_fmus):
    log = Log()
    r = run_system(coupled_linear_system(*linear_fmus, stop_time=0.05, step_size=0.01),
                   observers=[log])
    kinds = [c[0] for c in log.calls]
    assert kinds == ["init"] + ["step"] * 5 + ["end"]
    assert [c[1] for c in log.calls if c[0] == "step"] == [10_000_000 * k for k in range(1, 6)]
    assert log.calls[-1] == ("end", 50_000_000, None)
    # every parameter, applied or default, is in the view
    params = log.calls[0][2]
    assert params["A.x0"] == 1.0 and params["B.x0"] == 0.0 and params["B.a"] == -3.0
    assert log.closed >= 1 and r.n_steps == 5


def test_failure_ends_and_closes_observers(fmu_dir, linear_fmus):
    nan = build_fmu(CModel("nan_at_02", (CVar("y", causality="output", start=0.0),),
                           step="V(y) = (t >= 0.2 - 1e-9) ? INFINITY : 1.0;",
                           dependencies={"y": []}), fmu_dir)
    system = System("s", "s", (Component("N", str(nan)), Component("B", str(linear_fmus[0]))),
                    (Connection(V("N", "y"), V("B", "u")),), stop_time=1.0, step_size=0.1)
    log = Log()
    with pytest.raises(NonFiniteValueError) as info:
        run_system(system, observers=[log])
    assert (info.value.component, info.value.variable) == ("N", "y")
    assert info.value.time == pytest.approx(0.3)
    end = log.calls[-1]
    assert end[0] == "end" and end[2] is info.value and log.closed >= 1


def test_stop_signal_ends_the_run(fmu_dir):
    done = build_fmu(CModel("timer", (CVar("T", causality="parameter", start=0.35),
                                      CVar("done", "Boolean", "output", start=False)),
                            step="V(done) = (t + h >= V(T) - 1e-12);",
                            dependencies={"done": []}), fmu_dir)
    system = System("s", "s", (Component("c", str(done)),), stop_time=10.0, step_size=0.1,
                    stop_signal=V("c", "done"))
    r = run_system(system)
    assert r.stop_reason == "stop_signal" and r.end_time == pytest.approx(0.4)
    r = run_system(system, parameters=["c.T=0.75"])
    assert r.end_time == pytest.approx(0.8) and r.n_steps == 8


def test_manipulator_and_recorder(linear_fmus):
    system = coupled_linear_system(*linear_fmus, stop_time=0.5, step_size=0.1)
    system = System(system.name, system.path, system.components[:1], (),
                    system.parameters[:3], stop_time=0.5, step_size=0.1)
    events = ScheduledValues([(200_000_000, V("A", "u"), 5.0)])
    r = run_system(system, manipulators=[events], record=True)
    u = r.recording.signal("A.u")
    assert_allclose(r.recording.time, [0, 0.1, 0.2, 0.3, 0.4, 0.5], atol=1e-12)
    # set before the step starting at 0.2 s: seen in the values at its end
    assert_allclose(u, [0, 0, 0, 5, 5, 5])
    y = r.recording.signal("A.y")
    e = np.exp(-0.1)
    assert_allclose(y[2], np.exp(-0.2), rtol=1e-14)
    assert_allclose(y[3], e * y[2] + (1 - e) * 2 * 5, rtol=1e-14)


def test_scheduled_values_apply_in_time_order_whatever_their_order(linear_fmus):
    system = coupled_linear_system(*linear_fmus, stop_time=0.5, step_size=0.1)
    system = System(system.name, system.path, system.components[:1], (),
                    system.parameters[:3], stop_time=0.5, step_size=0.1)
    events = ScheduledValues([(300_000_000, V("A", "u"), -1.0),
                              (100_000_000, V("A", "u"), 5.0)])
    r = run_system(system, manipulators=[events], record=True)
    assert_allclose(r.recording.signal("A.u"), [0, 0, 5, 5, -1, -1])


def test_execution_closes_twice_and_frees(linear_fmus):
    ex = Execution(coupled_linear_system(*linear_fmus))
    with ex:
        ex.initialize()
        ex.step()
        assert ex.time_ns == 10_000_000
    ex.close()
    assert all(s._closed for s in ex.slaves.values())


def test_readers_and_fingerprints_follow_the_values(linear_fmus):
    """view.reader gives what view.values has; view.fingerprint changes exactly when a
    value of its names does, and is None where the names are not one run of a buffer."""
    class Watch(Observer):
        def __init__(self):
            self.rows = []

        def simulation_initialized(self, view, time_ns):
            names = [v.name for v in view.components["A"].variables]
            self.names = names
            self.read = view.reader("A", ["y", "u"])
            self.read_param = view.reader("A", ["a"])
            self.print_y = view.fingerprint("A", ["y"])
            self.print_a = view.fingerprint("A", ["a"])
            self.print_gap = (view.fingerprint("A", [names[0], names[2]])
                              if len(names) > 2 else None)
            self.step_complete(view, 0, time_ns)

        def step_complete(self, view, step_size_ns, time_ns):
            row = dict(zip(self.names, view.values("A")))
            self.rows.append((row, self.read(), self.read_param(), self.print_y(),
                              self.print_a()))

    watch = Watch()
    run_system(coupled_linear_system(*linear_fmus, stop_time=0.3, step_size=0.1),
               observers=[watch])
    assert watch.print_gap is None  # not one consecutive run
    for row, (y, u), (a,), _, _ in watch.rows:
        assert (y, u, a) == (row["y"], row["u"], row["a"])
    ys = [r[0]["y"] for r in watch.rows]
    assert len(set(ys)) == len(ys) > 2  # y moves at every step
    assert len({r[3] for r in watch.rows}) == len(ys)  # and so does its fingerprint
    assert len({r[4] for r in watch.rows}) == 1  # a parameter: one fingerprint


def test_a_value_the_fmu_rejects_at_setup_is_bad_input_with_its_message(fmu_dir):
    """No bounds declared, but the FMU itself refuses the value in fmi2SetReal."""
    from walkassist.errors import ParameterError
    picky = build_fmu(CModel("picky", (CVar("k", causality="parameter", start=1.0),
                                       CVar("y", causality="output", start=0.0)),
                             set_check='if (V(k) < 0) { logerr(c, "k must not be negative"); '
                                       "return fmi2Error; }",
                             dependencies={"y": []}), fmu_dir)
    system = System("p", "p", (Component("P", str(picky)),), (), (), stop_time=0.02,
                    step_size=0.01)
    assert run_system(system, parameters={"P.k": 2.0}).stop_reason == "stop_time"
    with pytest.raises(ParameterError) as info:
        run_system(system, parameters={"P.k": -1.0})
    assert info.value.exit_status == 2 and info.value.component == "P"
    assert "the FMU rejected a parameter value: fmi2SetReal returned error: " \
           "k must not be negative" in str(info.value)
