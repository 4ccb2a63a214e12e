"""The analysis on real runs: the real FMUs through the real master, logged by the real
MCAP observer.

The user-walker system (walker.fmu + human_speed.fmu, no controller) is a true
co-simulation loop: the user reads the walker's speed, the walker gets the user's push.
Its linearisation from the log must give the loop the models' equations give, and the
largest stable step predicted from the log must separate the real master's runs that
settle from those that do not.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from walkassist.analysis import stability as st
from walkassist.analysis.metrics import compute_metrics
from walkassist.recording.reader import load_run
from walkassist.recording.format import SIGNIFICANT_DIGITS

from images import tinted

_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    version="1.0" name="user-walker" generationTool="walkassist-tests">
  <ssd:System name="user-walker">
    <ssd:Elements>
      <ssd:Component name="walker" type="application/x-fmu-sharedlibrary" source="resources/walker.fmu">
        <ssd:Connectors>
          <ssd:Connector name="F" kind="input"><ssc:Real unit="N"/></ssd:Connector>
          <ssd:Connector name="v" kind="output"><ssc:Real unit="m/s"/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="human" type="application/x-fmu-sharedlibrary" source="resources/human_speed.fmu">
        <ssd:Connectors>
          <ssd:Connector name="v" kind="input"><ssc:Real unit="m/s"/></ssd:Connector>
          <ssd:Connector name="F" kind="output"><ssc:Real unit="N"/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="human" startConnector="F" endElement="walker" endConnector="F"/>
      <ssd:Connection startElement="walker" startConnector="v" endElement="human" endConnector="v"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="5">
    <ssd:Annotations>
      <ssc:Annotation type="org.walkassist.cosim">
        <wa:CoSimulation xmlns:wa="urn:walkassist:cosim:1" stepSize="0.01" algorithm="gauss-seidel"/>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""

#: Both wheels brake with K = 0.02 N m s/rad: the walker's speed is first order,
#: v' = (F - 2 K v / r^2) / m, and the user pushes it from 0.95 towards 1 m/s.
_GAIN = 0.02
_PARAMS = {"walker.v_start": 0.95, "walker.K_r": _GAIN, "walker.K_l": _GAIN}


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fmus")
    done = subprocess.run([sys.executable, "-m", "walkassist.cli", "build", "--out", str(out)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def user_walker(fmu_dir, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("user-walker")
    (folder / "resources").mkdir()
    for name in ("walker.fmu", "human_speed.fmu"):
        shutil.copy(fmu_dir / name, folder / "resources" / name)
    (folder / "SystemStructure.ssd").write_text(_SSD)
    return folder


def _run(system: Path, out: Path, **kwargs) -> Path:
    from walkassist.cosim import run_system
    from walkassist.cosim.observer.mcap_log import McapObserver

    run_system(system, parameters=dict(_PARAMS), observers=(McapObserver(out),), **kwargs)
    return out


def test_user_walker_loop_margins_match_the_models(user_walker, tmp_path):
    from walkassist.models.human import speed

    import control

    run = load_run(_run(user_walker, tmp_path / "run.mcap", stop_time=5.0))
    assert run.time("walker").size == 501 and not run.truncated
    res = st.run_loop_margins(run)
    assert res is not None
    # the loop from the models' own equations: user PI with lag, first-order walker
    p = speed.SpeedUserParameters()
    num, den = speed.transfer_function(p)
    walker = st.walker_parameters(run)
    plant = control.tf([1.0], [walker.m, 2 * _GAIN / walker.r ** 2])
    expected = st._margins(control.tf(list(num), list(den)) * plant, math.nan)
    assert_allclose(res.phase_margin, expected.phase_margin, atol=1e-6)
    assert_allclose(res.gain_crossover, expected.gain_crossover, rtol=1e-6)
    assert math.isinf(res.gain_margin) and math.isinf(expected.gain_margin)
    assert_allclose(np.sort_complex(res.closed_loop_poles),
                    np.sort_complex(expected.closed_loop_poles), atol=1e-6)
    assert res.stable
    m = compute_metrics(run)
    assert m["energy_injected"] == 0.0 and m["energy_dissipated"] > 0.0


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_predicted_largest_stable_step_separates_real_runs(user_walker, tmp_path, algorithm):
    base = load_run(_run(user_walker, tmp_path / "base.mcap", stop_time=1.0,
                         algorithm=algorithm))
    comps, _ = st.run_components(base, base.time("walker").size - 1)
    h_max = st.largest_stable_step(st.connected_part(comps), st.Algorithm(algorithm))
    assert 0.05 < h_max < 2.0
    settled = {}
    for factor in (0.85, 1.15):
        step = round(factor * h_max, 4)
        run = load_run(_run(user_walker, tmp_path / f"{factor}.mcap", stop_time=60.0,
                            step_size=step, algorithm=algorithm))
        # the algorithm of this API run (no --algorithm on a command line) comes from
        # the recording's provenance
        check = st.coupling_stability(run, n_points=2)
        assert check.algorithm is st.Algorithm(algorithm)
        assert check.ok is (factor < 1.0), check.verdict
        error = np.abs(run["walker.v"] - 1.0)
        n = error.size
        settled[factor] = error[-n // 3:].max() < 0.1 * error[: n // 3].max()
    assert settled == {0.85: True, 1.15: False}


def test_fmus_reproduce_the_log_and_the_linearisation(user_walker, tmp_path):
    from walkassist.analysis.fmu_check import fmu_cross_check

    run = load_run(_run(user_walker, tmp_path / "run.mcap", stop_time=3.0))
    walker = fmu_cross_check(run, "walker")
    human = fmu_cross_check(run, "human")
    assert walker.inputs == ("F", "K_r", "K_l") and human.inputs == ("v",)
    # the FMU replayed with the logged inputs lands on the logged outputs
    assert walker.replay_error < 1e-9 and human.replay_error < 1e-9
    # frozen-Jacobian ZOH over 10 ms vs the FMU's RK4 on the nonlinear model
    assert walker.max_rel_difference < 1e-3
    assert human.max_rel_difference < 1e-6  # linear between saturations
    # dv(t+H)/dF = (1 - exp(-c H / m)) / c for the first-order walker
    p = st.walker_parameters(run)
    c = 2 * _GAIN / p.r ** 2
    expected = (1.0 - math.exp(-c * walker.step / p.m)) / c
    assert_allclose(walker.fmu_sensitivity[walker.outputs.index("v"), 0], expected, rtol=1e-6)


@pytest.fixture(scope="module")
def paper_flat_10(fmu_dir, tmp_path_factory):
    from walkassist.app import run_scenario
    from walkassist.cosim.observer.mcap_log import McapObserver

    path = tmp_path_factory.mktemp("paper") / "paper-flat-10.mcap"
    result = run_scenario("paper-flat-10", fmu_dir=fmu_dir, observers=(McapObserver(path),))
    return path, result


def test_paper_flat_10_metrics_agree_with_the_master(paper_flat_10):
    path, result = paper_flat_10
    run = load_run(path)
    m = compute_metrics(run)
    assert m["reached_goal"] is result.reached_goal is True
    # the recording keeps SIGNIFICANT_DIGITS of each Real: x, y (< 10 m) and theta
    # (~1.6 rad) to within 5e-12 relative, a few 1e-11 absolute
    atol = 10.0 ** (2 - SIGNIFICANT_DIGITS)
    assert_allclose(m["final_position_error"], result.goal_error_position, atol=atol)
    assert_allclose(abs(m["final_heading_error"]), abs(result.goal_error_heading), atol=atol)
    for mode, seconds in result.mode_time.items():
        assert abs(m[f"time_in_{mode}"] - seconds) <= result.step_size + 1e-9, mode
    assert m["n_steps"] == result.n_steps
    # the paper's speed: about 1 m/s all the way
    assert m["speed_error_max"] < 0.1
    assert m["energy_dissipated"] > 0.0
    assert m["n_replans"] > 10 and m["replan_latency_max"] >= m["replan_latency_median"] > 0


def test_paper_flat_10_report(paper_flat_10, tmp_path):
    import json

    import matplotlib.image

    from walkassist import cli

    path, result = paper_flat_10
    assert cli.main(["analyze", str(path), "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "metrics.json").read_text())["metrics"]
    text = (tmp_path / "report.md").read_text()
    assert f"| `final_position_error` | m | {data['final_position_error']:.4g} |" in text
    assert data["stability_plant_ok"] is True  # passive all the way: dissipative
    # the paper's user is open-loop: nothing couples at the communication step (the
    # user-walker runs above judge a coupling that can fail)
    assert data["stability_coupling_rho"] == 0.0 and "the coupled map is empty" in text
    assert "walker (`walker.fmu`" in text and ": agree" in text
    for name in ("path", "states", "inputs", "poles"):
        assert matplotlib.image.imread(tmp_path / f"{name}.png").shape[0] > 300
    # the path in the passive mode's green, no active (red) or fallback (orange) stretch
    path = tmp_path / "path.png"
    assert tinted(path, "g") > 2000 and tinted(path, "r") == 0


def test_the_coupling_check_steps_in_the_recorded_order(user_walker, tmp_path):
    """A Gauss-Seidel run's coupling check steps the components in the order the master
    recorded (with it changed in the metadata, the check follows); a Jacobi run's
    recorded order (the system's) is not a stepping order and is not used."""
    import dataclasses
    import json

    run = load_run(_run(user_walker, tmp_path / "gs.mcap", stop_time=1.0,
                        algorithm="gauss-seidel"))
    order = json.loads(run.metadata["walkassist.provenance"]["coupling_order"])
    assert sorted(order) == ["human", "walker"]
    note = "Gauss-Seidel in the recorded stepping order: "
    assert note + ", ".join(order) in st.coupling_stability(run, n_points=1).notes
    provenance = dict(run.metadata["walkassist.provenance"],
                      coupling_order=json.dumps(order[::-1]))
    changed = dataclasses.replace(run, metadata={**run.metadata,
                                                 "walkassist.provenance": provenance})
    assert note + ", ".join(order[::-1]) in st.coupling_stability(changed, n_points=1).notes
    jacobi = load_run(_run(user_walker, tmp_path / "j.mcap", stop_time=1.0,
                           algorithm="jacobi"))
    assert not any(n.startswith(note) for n in st.coupling_stability(jacobi).notes)
