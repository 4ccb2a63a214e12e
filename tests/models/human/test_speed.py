"""The closed-loop user (models/human/speed.py): the documented law and its closed forms."""

from __future__ import annotations

import math

import pytest

from walkassist.errors import ParameterError
from walkassist.models.human import speed
from walkassist.models.human.paper import PaperUserParameters, paper_force
from walkassist.models.human.speed import SpeedUserParameters

P = SpeedUserParameters()


@pytest.mark.parametrize("v", [0.95, 1.0, 1.04])
def test_unsaturated_response_matches_the_closed_form(v):
    q0, F0 = speed.initial_state(P)
    state = (q0, F0)
    for k in range(1, 101):
        state = speed.integrate(state, 0.01, v, P)
        expect = speed.response_constant_error(0.01 * k, q0, F0, P.v_ref - v, P)
        assert state == pytest.approx(expect, abs=1e-9)


def test_slower_than_preferred_pushes_harder_faster_pushes_less():
    slow = speed.integrate(speed.initial_state(P), 0.5, 0.9, P)[1]
    same = speed.integrate(speed.initial_state(P), 0.5, 1.0, P)[1]
    fast = speed.integrate(speed.initial_state(P), 0.5, 1.1, P)[1]
    assert slow > same > fast
    assert same == pytest.approx(P.F_start, abs=1e-12)  # no error, no change


@pytest.mark.parametrize("v, bound", [(0.0, "F_max"), (3.0, "zero")])
def test_the_push_is_limited_and_never_pulls(v, bound):
    state = speed.initial_state(P)
    forces = []
    for _ in range(500):
        state = speed.integrate(state, 0.01, v, P)
        forces.append(state[1])
    assert all(0.0 <= f <= P.F_max for f in forces)
    if bound == "F_max":
        assert forces[-1] == pytest.approx(P.F_max, abs=1e-6)
    else:
        assert forces[-1] == pytest.approx(0.0, abs=1e-6)
    # anti-windup: once back at the preferred speed the push recovers within ~1 s
    back = state
    for _ in range(100):
        back = speed.integrate(back, 0.01, P.v_ref, P)
    assert 0.0 < back[1] < P.F_max


def test_transfer_function_is_the_linearised_law():
    num, den = speed.transfer_function(P)
    assert num == (P.K_p, P.K_i) and den == (P.T_m, 1.0, 0.0)
    # a small error e = amp cos(w t) (zero-mean integral): steady amplitude |G(j w)| amp
    for w in (0.5, 2.0, 8.0):
        amp, h = 1e-3, 0.002
        state, t, peak = speed.initial_state(P), 0.0, 0.0
        while t < 20.0 + 20.0 / w:
            v = P.v_ref - amp * math.cos(w * (t + 0.5 * h))  # midpoint of the held step
            state = speed.integrate(state, h, v, P, max_substep=h)
            t += h
            if t > 10.0:
                peak = max(peak, abs(state[1] - P.F_start))
        s = 1j * w
        gain = abs((num[0] * s + num[1]) / (den[0] * s * s + den[1] * s + den[2]))
        assert peak == pytest.approx(gain * amp, rel=0.02), w


def test_bad_parameters_are_refused_naming_them():
    for name, value in (("T_m", 0.0), ("K_p", -1.0), ("F_max", float("nan")),
                        ("F_start", 100.0)):
        with pytest.raises(ParameterError) as info:
            SpeedUserParameters(**{name: value}).validate()
        assert info.value.variable == name


def test_paper_user_is_the_papers_formula():
    assert paper_force(1.0, 10.0) == pytest.approx(10.0 * (1 + 0.2 * math.sin(math.pi / 2)))
    assert paper_force(2.0, 16.0) == pytest.approx(16.0, abs=1e-12)  # sin(pi) = 0
    assert min(paper_force(0.1 * k, 6.0) for k in range(100)) >= 6.0 * 0.8 - 1e-12
    with pytest.raises(ParameterError):
        PaperUserParameters(f_m=-1.0).validate()
    with pytest.raises(ParameterError):
        PaperUserParameters(ripple=1.5).validate()
