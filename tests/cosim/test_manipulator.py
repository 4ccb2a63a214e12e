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


# ======================================================================================
# At the edges of the documented semantics (docs/scenarios.md, docs/scenario.schema.json):
# zero, negative and equal settings, optional settings present and absent, a start and
# stop that are not 0, a retune mid-run; every value read from the recording.
# ======================================================================================

def row(s: float) -> int:
    """The row of the recording holding the value received for the step starting at
    ``s`` [s] (row 0: the initialisation; the step from s ends at s + H)."""
    return round(s / H) + 1


class Signals:
    """A recorded run: ``t``, the source's ``y``, what the sink received (``u``, ``w``)."""

    def __init__(self, recording):
        self.t = recording.time
        self.y, self.u = recording.signal("S.y"), recording.signal("K.u")
        self.w, self.kout = recording.signal("K.w"), recording.signal("S.kout")


@pytest.fixture
def run(source_fmu, sink_fmu):
    def run(*manipulators, events=(), shape=1, **system):
        sc = parse_scenario({"manipulator": list(manipulators), "event": list(events)})
        assert sc.problems == ()
        return Signals(run_system(_system(source_fmu, sink_fmu, shape=shape, **system),
                                  record=True, events=sc).recording)
    return run


def _stage(kind, **settings):
    return {"target": "K.u", "type": kind, **settings}


# -- saturate ------------------------------------------------------------------------

@pytest.mark.parametrize("bounds", [{"min": 0.0}, {"max": 0.0}, {"min": 0}, {"max": -0.0},
                                    {"min": -1.5, "max": -1.5}, {"min": 0.0, "max": 0.0},
                                    {"min": -2.5}, {"max": 1.25}, {"min": -1.0, "max": 2.0}])
def test_saturate_clips_at_every_bound_given_zero_and_equal_ones_too(run, bounds):
    r = run(_stage("saturate", **bounds))
    lo, hi = bounds.get("min", -math.inf), bounds.get("max", math.inf)
    assert_array_equal(r.u, np.clip(r.y, lo, hi))
    assert r.y.min() < lo or r.y.max() > hi  # it had something to clip
    if "min" in bounds:
        assert r.u.min() == lo
    if "max" in bounds:
        assert r.u.max() == hi


# -- bias, gain, override, stuck: zero and negative values ------------------------------

@pytest.mark.parametrize("offset", [0.0, -0.75, 2])
def test_bias_adds_its_offset_zero_and_negative_too(run, offset):
    r = run(_stage("bias", offset=offset))
    assert_array_equal(r.u, r.y + offset)


@pytest.mark.parametrize("factor", [0.0, -2.0, 1, 0.5])
def test_gain_multiplies_by_its_factor_zero_and_negative_too(run, factor):
    r = run(_stage("gain", factor=factor))
    assert_array_equal(r.u, r.y * factor)


@pytest.mark.parametrize("value", [0.0, -4.5])
def test_override_forces_its_value_zero_too_from_its_start_to_its_stop(run, value):
    r = run(_stage("override", value=value, start=0.25, stop=0.6))
    a, b = row(0.25), row(0.6)
    assert_array_equal(r.u[a:b], value)
    assert_array_equal(r.u[:a], r.y[:a])
    assert_array_equal(r.u[b:], r.y[b:])


@pytest.mark.parametrize("value", [None, 0.0, -1.25])
def test_stuck_holds_the_value_at_its_start_or_the_given_one_zero_too(run, value):
    settings = {} if value is None else {"value": value}
    r = run(_stage("stuck", start=0.37, stop=0.73, **settings))
    a, b = row(0.37), row(0.73)
    held = r.y[a] if value is None else value
    assert r.y[a] != 0.0
    assert_array_equal(r.u[a:b], held)
    assert_array_equal(r.u[:a], r.y[:a])
    assert_array_equal(r.u[b:], r.y[b:])


def test_a_stuck_stage_started_again_takes_the_value_of_its_new_start(run):
    r = run({"name": "freeze", **_stage("stuck", start=0.2)},
            events=[{"time": 0.4, "stop": "freeze"}, {"time": 0.6, "start": "freeze"}])
    assert_array_equal(r.u[row(0.2):row(0.4)], r.y[row(0.2)])
    assert_array_equal(r.u[row(0.4):row(0.6)], r.y[row(0.4):row(0.6)])
    assert_array_equal(r.u[row(0.6):], r.y[row(0.6)])
    assert r.y[row(0.6)] != r.y[row(0.2)]


# -- quantize --------------------------------------------------------------------------

@pytest.mark.parametrize("step", [0.5, 1.0, 0.3])
def test_quantize_rounds_half_up_negative_values_too(run, step):
    r = run(_stage("quantize", step=step))
    assert_array_equal(r.u, step * np.floor(r.y / step + 0.5))
    assert (r.y < 0).any() and (r.u < 0).any()


def test_quantize_at_the_half_way_points(source_fmu, sink_fmu):
    # the ramp y = t (exact multiples of 0.125 at t = k/8 s: 0.125 s is 12.5 steps of
    # 0.01 s, so with steps of 1/64 s): half-way values go up, also below zero (bias)
    sc = parse_scenario({"manipulator": [_stage("bias", offset=-0.5),
                                          _stage("quantize", step=0.25)]})
    r = Signals(run_system(_system(source_fmu, sink_fmu, shape=0, step_size=1 / 64,
                                   stop_time=1.0), record=True, events=sc).recording)
    x = r.y - 0.5
    assert_array_equal(r.u, 0.25 * np.floor(x / 0.25 + 0.5))
    half = np.isin(x, [-0.375, -0.125, 0.125, 0.375])
    assert half.sum() == 4
    assert_array_equal(r.u[half], x[half] + 0.125)  # up, not to even or away from zero


# -- delay -----------------------------------------------------------------------------

def test_a_delay_of_zero_passes_the_value_on(run):
    r = run(_stage("delay", delay=0.0, initial=5.0))
    assert_array_equal(r.u, r.y)


def test_a_delay_started_late_has_its_history(run):
    n = 8
    r = run(_stage("delay", delay=n * H, start=0.3, stop=0.7))
    a, b = row(0.3), row(0.7)
    assert_array_equal(r.u[:a], r.y[:a])
    assert_array_equal(r.u[a:b], r.y[a - n:b - n])  # not the initial value: its history
    assert_array_equal(r.u[b:], r.y[b:])


def test_a_delay_retuned_mid_run_is_the_new_delay_at_once(run):
    """Longer: the samples it did not keep are its oldest one until it has them (a
    delay of 3 steps keeps 4); shorter: the newer ones it has."""
    r = run({"name": "lag", **_stage("delay", delay=3 * H)},
            events=[{"time": 0.5, "retune": "lag", "delay": 7 * H},
                    {"time": 0.8, "retune": "lag", "delay": 2 * H}])
    a, b = row(0.5), row(0.8)
    assert_array_equal(r.u[3:a], r.y[:a - 3])
    assert_array_equal(r.u[a:a + 4], r.y[a - 4])      # the oldest kept, until ...
    assert_array_equal(r.u[a + 4:b], r.y[a - 3:b - 7])  # ... 7 steps late
    assert_array_equal(r.u[b:], r.y[b - 2:-2])


# -- noise -----------------------------------------------------------------------------

def test_noise_of_zero_deviation_adds_its_mean_only(run):
    for table, mean in ((_stage("noise", distribution="gaussian", std=0.0), 0.0),
                        (_stage("noise", distribution="gaussian", mean=-0.5), -0.5),
                        (_stage("noise", distribution="uniform", half_width=0.0, mean=2.0), 2.0)):
        r = run(table)
        assert_array_equal(r.u, r.y + mean)


def test_noise_seed_absent_is_seed_0_and_its_draws_go_on_while_inactive(run):
    base = _stage("noise", distribution="gaussian", std=1.0)
    r0, r1 = run(base), run({**base, "seed": 0})
    assert_array_equal(r0.u, r1.u)
    z = r0.u - r0.y
    assert np.all(z != 0.0)
    late = run({**base, "start": 0.4})
    a = row(0.4)
    assert_array_equal(late.u[:a], late.y[:a])
    assert_array_equal(late.u[a:] - late.y[a:], z[a:])  # the same draws at the same steps


def test_noise_retuned_mid_run_scales_the_same_draws(run):
    base = _stage("noise", distribution="uniform", half_width=1.0, seed=7)
    plain = run(base)
    r = run({"name": "n", **base}, events=[{"time": 0.5, "retune": "n", "half_width": 3.0}])
    a = row(0.5)
    z = plain.u - plain.y
    assert np.all(np.abs(z) < 1.0)
    assert_array_equal(r.u[:a], plain.u[:a])
    np.testing.assert_allclose((r.u[a:] - r.y[a:]) / 3.0, z[a:], rtol=1e-12, atol=1e-12)


# -- rate limit ------------------------------------------------------------------------

def test_a_rate_limit_started_late_starts_from_the_current_value(run):
    rate = 2.0
    r = run(_stage("rate-limit", rate=rate, start=0.3))
    a = row(0.3)
    assert_array_equal(r.u[:a], r.y[:a])
    prev = r.u[a - 1]
    for k in range(a, len(r.t)):
        assert r.u[k] == prev + float(np.clip(r.y[k] - prev, -rate * H, rate * H)), k
        prev = r.u[k]
    assert np.any(r.u[a:] != r.y[a:])


def test_a_rate_limit_retuned_mid_run(run):
    r = run({"name": "slew", **_stage("rate-limit", rate=1.0)},
            events=[{"time": 0.5, "retune": "slew", "rate": 4.0}])
    d = np.abs(np.diff(r.u))
    a = row(0.5)
    assert d[1:a - 1].max() == pytest.approx(1.0 * H, rel=1e-9)
    assert d[a - 1:].max() == pytest.approx(4.0 * H, rel=1e-9)


# -- dropout ---------------------------------------------------------------------------

def _lost_by_period(start, period, duration, n):
    """Rows whose sample is lost: the steps starting in the first ``duration`` of every
    ``period`` counted from ``start``."""
    lost = np.zeros(n, dtype=bool)
    for k in range(1, n):
        s_ns = round((k - 1) * H * 1e9)
        if s_ns >= round(start * 1e9):
            lost[k] = (s_ns - round(start * 1e9)) % round(period * 1e9) < round(duration * 1e9)
    return lost


@pytest.mark.parametrize("start", [0.0, 0.25, 0.37])
@pytest.mark.parametrize("duration", [None, 0.03])
def test_a_periodic_dropout_counts_its_periods_from_its_start(run, start, duration):
    settings = {"period": 0.1} if duration is None else {"period": 0.1, "duration": duration}
    if start:
        settings["start"] = start
    r = run(_stage("dropout", **settings))
    lost = _lost_by_period(start, 0.1, H if duration is None else duration, len(r.t))
    first = row(start)
    assert lost[first] and not lost[first - 1] and lost.sum() > 5  # from its start on
    for k in range(len(r.t)):
        assert r.u[k] == (r.u[k - 1] if lost[k] else r.y[k]), k


def test_a_dropout_with_a_value_of_zero_gives_zero(run):
    r = run(_stage("dropout", period=0.1, duration=0.02, value=0.0, start=0.15))
    lost = _lost_by_period(0.15, 0.1, 0.02, len(r.t))
    assert lost.sum() == 18
    assert_array_equal(r.u[lost], 0.0)
    assert_array_equal(r.u[~lost], r.y[~lost])


@pytest.mark.parametrize("p", [0.0, 1.0])
def test_a_dropout_probability_of_0_loses_nothing_of_1_everything(run, p):
    r = run(_stage("dropout", probability=p, value=-9.0))
    if p == 0.0:
        assert_array_equal(r.u[1:], r.y[1:])
    else:
        assert_array_equal(r.u[1:], -9.0)


# -- targets, names, enabled -----------------------------------------------------------

def test_an_output_a_connection_and_an_input_are_the_same_target_here(run):
    by = [run({"target": t, "type": "bias", "offset": 1.0})
          for t in ("K.u", "S.y", "S.y -> K.u")]
    for r in by:
        assert_array_equal(r.u, r.y + 1.0)
        assert_array_equal(r.y, by[0].y)


def test_a_disabled_stage_waits_for_its_start_event_by_its_default_name(run):
    r = run(_stage("bias", offset=1.0, enabled=False),
            events=[{"time": 0.4, "start": "bias:K.u"},
                    {"time_ns": 700_000_000, "stop": "bias:K.u"}])
    a, b = row(0.4), row(0.7)
    assert_array_equal(r.u[:a], r.y[:a])
    assert_array_equal(r.u[a:b], r.y[a:b] + 1.0)
    assert_array_equal(r.u[b:], r.y[b:])


# -- events -----------------------------------------------------------------------------

@pytest.mark.parametrize("start", [None, 2.0, -1.0, 0.0])
def test_a_ramp_goes_from_its_from_or_the_value_to_its_to(run, start):
    ev = {"time": 0.2, "ramp": "K.w", "to": 1.0, "duration": 0.4}
    if start is not None:
        ev["from"] = start
    r = run(events=[{"time": 0.1, "set": "K.w", "value": 0.5}, ev])
    a0 = 0.5 if start is None else start
    for k in range(row(0.2), row(0.6)):
        s = (k - 1) * H
        assert r.w[k] == pytest.approx(a0 + (1.0 - a0) * (s - 0.2) / 0.4, abs=1e-12), k
    assert r.w[row(0.2)] == a0
    assert_array_equal(r.w[row(0.6):], 1.0)
    assert_array_equal(r.w[row(0.1):row(0.2)], 0.5)


def test_a_set_event_by_time_ns_and_at_the_start_time(run):
    r = run(events=[{"time_ns": 0, "set": "S.k", "value": -3.0},
                    {"time_ns": 450_000_000, "set": "S.k", "value": 0.0},
                    {"time": 0.45, "set": "K.w", "value": 0}])
    assert r.kout[0] == -3.0
    assert_array_equal(r.kout[:row(0.45)], -3.0)
    assert_array_equal(r.kout[row(0.45):], 0.0)
    assert_array_equal(r.w[:row(0.45)], 0.0)
