"""cosim/manipulator.py: signal manipulators and timed events on C FMUs, through the
real master, checked step by step against their definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import fmu_dir  # noqa: F401 (fixture)
from walkassist.cosim import Execution, Observer, run_system
from walkassist.cosim.scenario import (Scenario, parse_scenario, parse_short_event,
                                       parse_short_manipulator)
from walkassist.errors import ConfigurationError
from walkassist.cosim.ssp.system import Component, Connection, ParameterValue, System, VariableId

V = VariableId
H = 0.01


@pytest.fixture(scope="module")
def source_fmu(fmu_dir):
    # y = t + h (a ramp) or a sine, at the end of each step; k: a parameter echoed by kout
    return build_fmu(CModel("msource", (
        CVar("shape", "Integer", "parameter", start=0),
        CVar("k", causality="parameter", start=1.0, variability="tunable"),
        CVar("c", causality="parameter", start=1.0),
        CVar("y", causality="output", start=0.0),
        CVar("kout", causality="output", start=0.0)),
        step="double tt = t + h; V(y) = V(shape) ? 3.0 * sin(2.0 * M_PI * tt) : tt; "
             "V(kout) = V(k);",
        init="V(y) = 0.0; V(kout) = V(k);",
        dependencies={"y": [], "kout": []}), fmu_dir)


@pytest.fixture(scope="module")
def sink_fmu(fmu_dir):
    # u: connected input; w: an unconnected input; s integrates u
    return build_fmu(CModel("msink", (
        CVar("u", causality="input", start=0.0),
        CVar("w", causality="input", start=0.0),
        CVar("s", causality="output", start=0.0)),
        step="V(s) += V(u) * h;", dependencies={"s": []}), fmu_dir)


def _system(source_fmu, sink_fmu, *, shape=0, stop_time=1.0, step_size=H, multiple=1):
    return System("m", "m", (Component("S", str(source_fmu)),
                             Component("K", str(sink_fmu), step_multiple=multiple)),
                  (Connection(V("S", "y"), V("K", "u")),),
                  (ParameterValue(V("S", "shape"), "Integer", shape),),
                  stop_time=stop_time, step_size=step_size)


def _manip(*tables) -> Scenario:
    sc = parse_scenario({"manipulator": list(tables)})
    assert sc.problems == ()
    return sc


def test_a_delayed_ramp_equals_the_shifted_ramp_exactly(source_fmu, sink_fmu):
    system = _system(source_fmu, sink_fmu)
    plain = run_system(system, record=True).recording
    n = 8
    delayed = run_system(system, record=True, events=parse_short_manipulator(
        "delay", f"K.u={n * H}")).recording
    u0, u = plain.signal("K.u"), delayed.signal("K.u")
    assert len(u) == len(u0) == 101
    assert_array_equal(u[n:], u0[:-n])          # bit for bit, shifted by n steps
    assert_array_equal(u[:n], np.full(n, u0[0]))  # the first value until then
    # the source output is recorded unmanipulated
    assert_array_equal(delayed.signal("S.y"), plain.signal("S.y"))
    # with an initial value
    d2 = run_system(system, record=True, events=_manip(
        {"target": "K.u", "type": "delay", "delay": n * H, "initial": -1.0})).recording
    assert_array_equal(d2.signal("K.u")[:n], -1.0)   # the initial value for n steps
    assert_array_equal(d2.signal("K.u")[n:], u0[:-n])


def test_a_delay_on_a_multirate_receiver_counts_its_steps(source_fmu, sink_fmu):
    system = _system(source_fmu, sink_fmu, multiple=2)
    plain = run_system(system, record=True).recording
    d = run_system(system, record=True, events=_manip(
        {"target": "S.y", "type": "delay", "delay": 4 * H})).recording
    # the sink receives every 2 steps; 0.04 s = 2 of its samples
    assert_array_equal(d.signal("K.u")[4:], plain.signal("K.u")[:-4])


class _Values(Observer):
    """Every value of K.u and K.w after each step, as numpy arrays."""

    def __init__(self):
        self.u, self.w = [], []

    def step_complete(self, view, step_size_ns, time_ns):
        self.u.append(view.value("K.u"))
        self.w.append(view.value("K.w"))


def _noise_run(source_fmu, sink_fmu, spec: str):
    obs = _Values()
    run_system(_system(source_fmu, sink_fmu, stop_time=100.0, step_size=1e-3),
               observers=[obs], events=parse_short_manipulator("noise", spec))
    return np.array(obs.w)


def test_seeded_noise_repeats_and_has_the_asked_moments(source_fmu, sink_fmu):
    n = 100_000
    a = _noise_run(source_fmu, sink_fmu, "K.w=gaussian:1.5:mean=0.5:seed=3")
    b = _noise_run(source_fmu, sink_fmu, "K.w=gaussian:1.5:mean=0.5:seed=3")
    c = _noise_run(source_fmu, sink_fmu, "K.w=gaussian:1.5:mean=0.5:seed=4")
    assert len(a) == n
    assert a.tobytes() == b.tobytes()           # bit for bit
    assert not np.array_equal(a, c)
    # 5 standard errors: mean 1.5/sqrt(n), std about 1.5/sqrt(2n)
    assert abs(a.mean() - 0.5) < 5 * 1.5 / math.sqrt(n)
    assert abs(a.std() - 1.5) < 5 * 1.5 / math.sqrt(2 * n)
    u = _noise_run(source_fmu, sink_fmu, "K.w=uniform:2.0:seed=1")
    assert abs(u.mean()) < 5 * (2 / math.sqrt(3)) / math.sqrt(n)
    assert abs(u.std() - 2 / math.sqrt(3)) < 0.01 and -2.0 <= u.min() and u.max() < 2.0


def _run(source_fmu, sink_fmu, *tables):
    r = run_system(_system(source_fmu, sink_fmu, shape=1), record=True,
                   events=_manip(*tables)).recording
    return r.time, r.signal("S.y"), r.signal("K.u")


def test_quantisation_and_saturation_match_their_definitions(source_fmu, sink_fmu):
    t, y, u = _run(source_fmu, sink_fmu, {"target": "K.u", "type": "quantize", "step": 0.5},
                   {"target": "K.u", "type": "saturate", "min": -1.2, "max": 2.0})
    expect = np.clip(0.5 * np.floor(y / 0.5 + 0.5), -1.2, 2.0)
    assert_array_equal(u, expect)
    assert u.max() == 2.0 and u.min() == -1.2 and y.max() > 2.9  # the limits acted


def test_order_of_composition_matters(source_fmu, sink_fmu):
    _, y, u = _run(source_fmu, sink_fmu, {"target": "K.u", "type": "gain", "factor": 2.0},
                   {"target": "K.u", "type": "bias", "offset": 1.0})
    assert_array_equal(u, y * 2.0 + 1.0)
    _, y, u = _run(source_fmu, sink_fmu, {"target": "K.u", "type": "bias", "offset": 1.0},
                   {"target": "K.u", "type": "gain", "factor": 2.0})
    assert_array_equal(u, (y + 1.0) * 2.0)


def test_periodic_dropout_holds_the_last_value(source_fmu, sink_fmu):
    t, y, u = _run(source_fmu, sink_fmu, {"target": "K.u", "type": "dropout", "period": 0.1,
                                          "duration": 0.03})
    dropped = 0
    for k in range(1, len(t)):
        start_ns = round((t[k] - H) * 1e9)  # the sample of the step that ended at t[k]
        if start_ns % 100_000_000 < 30_000_000:
            assert u[k] == u[k - 1]
            dropped += 1
        else:
            assert u[k] == y[k]
    assert dropped == 30  # 3 of every 10 samples (the first holds the initial value)


def test_random_dropout_sets_a_value(source_fmu, sink_fmu):
    t, y, u = _run(source_fmu, sink_fmu, {"target": "K.u", "type": "dropout",
                                          "probability": 0.3, "value": 7.0, "seed": 5})
    lost = u[1:] == 7.0
    assert_array_equal(u[1:][~lost], y[1:][~lost])
    assert 15 <= lost.sum() <= 45  # 100 samples, p = 0.3


def test_stuck_at_freezes_from_its_start(source_fmu, sink_fmu):
    t, y, u = _run(source_fmu, sink_fmu, {"target": "K.u", "type": "stuck", "start": 0.5,
                                          "stop": 0.8})
    k0 = int(np.argmin(np.abs(t - 0.51)))  # the step starting at 0.5 s ends at 0.51 s
    k1 = int(np.argmin(np.abs(t - 0.81)))
    assert_array_equal(u[:k0], y[:k0])
    assert_array_equal(u[k0:k1], np.full(k1 - k0, y[k0]))
    assert_array_equal(u[k1:], y[k1:])


def test_rate_limit_and_override(source_fmu, sink_fmu):
    t, y, u = _run(source_fmu, sink_fmu, {"target": "K.u", "type": "rate-limit", "rate": 5.0})
    assert np.all(np.abs(np.diff(u[1:])) <= 5.0 * H + 1e-12)
    assert np.max(np.abs(np.diff(y))) > 0.15  # the sine is faster than that
    prev = u[1]
    for k in range(2, len(t)):
        assert u[k] == prev + float(np.clip(y[k] - prev, -5.0 * H, 5.0 * H))
        prev = u[k]
    t, y, u = _run(source_fmu, sink_fmu, {"target": "S.y -> K.u", "type": "override",
                                          "value": 0.25, "start": 0.2})
    k0 = int(np.argmin(np.abs(t - 0.21)))
    assert_array_equal(u[k0:], 0.25)
    assert_array_equal(u[1:k0], y[1:k0])


class _Log(Observer):
    def __init__(self):
        self.events = []

    def event_logged(self, time_ns, level, source, message):
        self.events.append((time_ns, source, message))


def test_an_event_sets_a_parameter_at_exactly_its_step(source_fmu, sink_fmu):
    log = _Log()
    r = run_system(_system(source_fmu, sink_fmu), record=True, observers=[log],
                   events=parse_short_event("0.3:S.k=5"))
    t, kout = r.recording.time, r.recording.signal("S.kout")
    k = int(np.argmin(np.abs(t - 0.3)))
    assert np.all(kout[:k + 1] == 1.0) and np.all(kout[k + 1:] == 5.0)
    assert (300_000_000, "scenario", "set S.k = 5") in log.events


def test_a_fixed_parameter_changes_only_at_the_start(source_fmu, sink_fmu):
    with pytest.raises(ConfigurationError, match="S.c is a fixed parameter"):
        run_system(_system(source_fmu, sink_fmu), events=parse_short_event("0.3:S.c=5"))
    log = _Log()
    r = run_system(_system(source_fmu, sink_fmu), observers=[log],
                   events=parse_short_event("0:S.k=4"))
    assert r.final["S.kout"] == 4.0  # set before initialisation
    assert (0, "scenario", "set S.k = 4") in log.events


def test_ramp_start_stop_and_retune_events(source_fmu, sink_fmu):
    log = _Log()
    sc = parse_scenario({
        "manipulator": [{"name": "lag", "target": "K.u", "type": "bias", "offset": 1.0,
                         "enabled": False}],
        "event": [{"time": 0.2, "ramp": "K.w", "to": 1.0, "duration": 0.1},
                  {"time": 0.4, "start": "lag"},
                  {"time": 0.6, "retune": "lag", "offset": 2.0},
                  {"time": 0.8, "stop": "lag"}]})
    assert sc.problems == ()
    r = run_system(_system(source_fmu, sink_fmu), record=True, observers=[log], events=sc)
    t, y, u, w = (r.recording.time, r.recording.signal("S.y"), r.recording.signal("K.u"),
                  r.recording.signal("K.w"))
    at = {round(x * 100): i for i, x in enumerate(t)}
    assert w[at[20]] == 0.0 and w[at[21]] == 0.0  # the ramp starts at its value, 0
    assert w[at[26]] == pytest.approx(0.5, abs=1e-12) and w[at[31]] == 1.0 and w[-1] == 1.0
    assert_array_equal(u[at[41]:at[61]], y[at[41]:at[61]] + 1.0)
    assert_array_equal(u[at[61]:at[81]], y[at[61]:at[81]] + 2.0)
    assert_array_equal(u[at[81]:], y[at[81]:])
    assert_array_equal(u[1:at[41]], y[1:at[41]])
    messages = [(round(tn / 1e7), m) for tn, s, m in log.events if s in ("scenario", "manipulator")]
    assert (40, "started lag (bias on K.u)") in messages
    assert (80, "stopped lag (bias on K.u)") in messages
    assert (60, "retune lag: offset = 2.0") in messages
    assert (30, "ramp of K.w ended at 1.0") in messages


def test_no_manipulators_no_modifier(source_fmu, sink_fmu):
    with Execution(_system(source_fmu, sink_fmu)) as ex:
        assert all(not p.modified for p in ex.algorithm.ports.values())
