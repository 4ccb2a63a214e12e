"""cosim/live/realtime.py: pacing master time to the wall clock."""

from __future__ import annotations

import math

import pytest

from cosim_fixtures import coupled_linear_system, fmu_dir, linear_fmus  # noqa: F401
from walkassist.cosim import run_system
from walkassist.cosim.live.realtime import RealTimePacer, WallClockPacer, check_factor
from walkassist.errors import ConfigurationError


class FakeClock:
    """A wall clock that advances only by sleeping or by ``work``."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds

    def work(self, seconds: float) -> None:
        self.now += seconds


@pytest.mark.parametrize("bad", [0, -1.0, math.nan, math.inf, "fast", None])
def test_factor_must_be_finite_and_positive(bad):
    with pytest.raises(ConfigurationError, match="real-time factor"):
        check_factor(bad)
    with pytest.raises(ConfigurationError):
        RealTimePacer(bad)


@pytest.mark.parametrize("factor", [1.0, 0.5, 4.0])
def test_steps_are_due_at_their_time_over_the_factor(factor):
    clock = FakeClock()
    pacer = WallClockPacer(factor, clock=clock, sleep=clock.sleep)
    pacer.start(0)
    step_ns = 10_000_000
    for k in range(1, 101):
        clock.work(0.002)  # the step's own work, 2 ms of wall
        assert pacer.wait_until(k * step_ns) == 0.0
        assert clock.now == pytest.approx(100.0 + k * 0.01 / factor)
    assert clock.slept == pytest.approx([0.01 / factor - 0.002] * 100)
    report = pacer.report()
    assert report.worst_lag == 0 and report.late_steps == 0 and report.steps == 100
    assert report.simulated_time == pytest.approx(1.0)
    assert report.wall_time == pytest.approx(1.0 / factor)


def test_a_late_step_is_lag_and_the_next_is_due_at_its_own_time():
    clock = FakeClock()
    pacer = WallClockPacer(1.0, clock=clock, sleep=clock.sleep)
    pacer.start(0)
    clock.work(0.005)
    assert pacer.wait_until(10_000_000) == 0.0          # on time: slept 5 ms
    clock.work(0.035)                                   # a step of 35 ms
    assert pacer.wait_until(20_000_000) == pytest.approx(0.025)
    clock.work(0.001)                                   # 1 ms: due at 30 ms, now 46 ms
    assert pacer.wait_until(30_000_000) == pytest.approx(0.016)
    clock.work(0.001)                                   # now 47 ms, due 40 ms
    assert pacer.wait_until(40_000_000) == pytest.approx(0.007)
    clock.work(0.001)                                   # now 48 ms, due 50 ms: caught up
    assert pacer.wait_until(50_000_000) == 0.0
    assert clock.now == pytest.approx(100.05)
    report = pacer.report()
    assert report.worst_lag == pytest.approx(0.025) and report.late_steps == 3


@pytest.mark.parametrize("factor", [2.0, 0.5])
def test_real_master_paced(linear_fmus, factor):
    pacer = RealTimePacer(factor)
    result = run_system(coupled_linear_system(*linear_fmus, stop_time=0.5, step_size=0.01),
                        observers=[pacer])
    report = pacer.report
    assert report.steps == result.n_steps == 50
    assert report.simulated_time == pytest.approx(0.5)
    # never ahead of the clock; how far behind a loaded machine makes it is what the
    # report's lag says (test_a_late_step_is_lag...), not a bound of this test
    assert report.wall_time >= 0.5 / factor - 1e-9
    assert result.wall_time >= 0.5 / factor
