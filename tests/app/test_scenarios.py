"""The paper's system through the three real FMUs (walker, human, controller).

Kept in one module (the slow part of the master's tests) so that it can run in parallel
with the rest. The FMUs are those of ``build/fmus`` when current, else a fresh build.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import fmpy.ssp
import numpy as np
import pytest
from mcap.reader import make_reader
from numpy.testing import assert_allclose

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import human_model
from walkassist import cli
from walkassist.app import run_scenario, run_walkassist
from walkassist.cosim import run_system
from walkassist.cosim.fmi.description import Implementation, describe_fmu
from walkassist.cosim.observer.mcap_log import McapObserver
from walkassist.recording.reader import load_run
from walkassist.app.scenarios import SCENARIOS
from walkassist.fmu_build.build import discover_slaves, ensure_built, is_up_to_date

REPO = Path(__file__).resolve().parents[2]
GOAL_POSITION = 0.01              # [m]: the README promises 1 cm
GOAL_HEADING = math.radians(0.1)  # [rad]: and 0.1 degree


@pytest.fixture(scope="module")
def paper_fmus(tmp_path_factory) -> Path:
    names = discover_slaves()
    assert {"walker", "human_paper", "controller"} <= set(names)
    built = REPO / "build" / "fmus"
    if all(is_up_to_date(built / f"{n}.fmu", n) for n in names):
        return built
    out = tmp_path_factory.mktemp("paper_fmus")
    ensure_built(out, ["walker", "human_paper", "controller"])
    return out


def _assert_reached(r, *, heading=GOAL_HEADING):
    assert r.stop_reason == "stop_signal", r.summary()
    assert r.goal_error_position <= GOAL_POSITION, r.summary()
    assert abs(r.goal_error_heading) <= heading, r.summary()


@pytest.mark.parametrize("name", [n for n in SCENARIOS if n.startswith("paper-")])
def test_paper_scenarios_reach_the_goal(name, paper_fmus):
    r = run_scenario(name, fmu_dir=paper_fmus)
    _assert_reached(r)
    assert r.reached_goal is True
    assert sum(r.mode_time.values()) == pytest.approx(r.end_time, abs=1e-9)
    assert r.mode_time["passive"] > 0  # the paper's scheme: passive as much as possible


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_human_model_from_c_swapped_in(fmi_version, paper_fmus, tmp_path):
    # a user model this project's build did not make: compiled C, FMI 2.0 or 3.0,
    # one input (v) of the interface, connected by name
    fmu = build_fmu(human_model(f"c_human{fmi_version}", fmi_version=fmi_version), tmp_path)
    r = run_scenario("paper-flat-16", fmu_dir=paper_fmus, replacements={"human": fmu},
                     record=True)
    _assert_reached(r)
    assert any("human.v: connected by name from walker.v" in w for w in r.warnings)
    # it is really the C model: it has the input v (human_paper has none) and pushes
    # f_m (1 + ripple sin(2 pi f t)), halved above 1.2 m/s
    assert "human.v" in r.final
    t = r.recording.time[1:]
    f = r.recording.signal("human.F")[1:]
    v_seen = r.recording.signal("human.v")[1:]
    for k in (0, len(t) // 2, len(t) - 1):
        push = 16 * (1 + 0.2 * math.sin(2 * math.pi * 0.25 * t[k]))
        assert f[k] == pytest.approx(push * (0.5 if v_seen[k] > 1.2 else 1.0), rel=1e-12)
    assert r.final["human.f_m"] == 16.0


def test_a_model_exchange_only_human_model_from_c_brings_the_walker_to_the_goal(
        paper_fmus, tmp_path):
    # a push that builds up with a lag, F' = (f_m (1 + ripple sin(w t)) - F) / tau: a Model
    # Exchange FMU only (no co-simulation interface), integrated by the master with CVODE
    model = CModel("me_human", (
        CVar("f_m", causality="parameter", start=10.0, unit="N"),
        CVar("ripple", causality="parameter", start=0.2),
        CVar("frequency", causality="parameter", start=0.25, unit="Hz"),
        CVar("tau", causality="parameter", start=0.2, unit="s"),
        CVar("F", causality="output", start=10.0, unit="N"), CVar("der_F")),
        model_exchange=True, co_simulation=False, states=(("F", "der_F"),),
        deriv="V(der_F) = (V(f_m) * (1.0 + V(ripple) * sin(2.0 * M_PI * V(frequency) * t))"
              " - V(F)) / V(tau);",
        init="V(F) = V(f_m);", dependencies={"F": []})
    fmu = build_fmu(model, tmp_path)
    assert describe_fmu(fmu).implementation is Implementation.MODEL_EXCHANGE
    r = run_scenario("paper-flat-16", fmu_dir=paper_fmus, replacements={"human": fmu},
                     record=True)
    _assert_reached(r)
    # the recorded push is the ODE's solution: A + A r (sin wt - wT cos wt) / (1 + (wT)^2)
    # + A r wT / (1 + (wT)^2) exp(-t / T)
    a, rip, w, tau = 16.0, 0.2, 2 * math.pi * 0.25, 0.2
    t = r.recording.time
    k = rip * a / (1 + (w * tau) ** 2)
    exact = a + k * (np.sin(w * t) - w * tau * np.cos(w * t)) + k * w * tau * np.exp(-t / tau)
    assert_allclose(r.recording.signal("human.F"), exact, rtol=1e-4)


def test_walkassist_run_from_the_command_line(paper_fmus, tmp_path):
    out = tmp_path / "flat16.mcap"
    proc = subprocess.run([sys.executable, "-m", "walkassist.cli", "run", "--scenario",
                           "paper-flat-16", "--fmu-dir", str(paper_fmus), "--out", str(out),
                           "--json"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["reached_goal"] is True and summary["recording"] == str(out)
    assert set(summary["mode_time"]) == {"passive", "passive_free_heading", "active",
                                         "fallback", "done"}
    from mcap.reader import make_reader
    with open(out, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/walker", "/human", "/controller"} <= topics


def test_exported_archive_runs_like_the_scenario(paper_fmus, tmp_path):
    from walkassist import cli
    ssp = tmp_path / "slope.ssp"
    assert cli.main(["export-ssp", "--scenario", "paper-slope-16", "--fmu-dir",
                     str(paper_fmus), str(ssp)]) == 0
    a = run_scenario("paper-slope-16", fmu_dir=paper_fmus, stop_time=3.0)
    b = run_system(ssp, stop_time=3.0)
    for key in ("walker.x", "walker.y", "walker.theta", "walker.z", "controller.K_r"):
        assert b.final[key] == a.final[key]


def test_paper_coupling_order_comes_from_the_declared_dependencies(paper_fmus):
    from walkassist.cosim.algorithm import plan_coupling
    from walkassist.app.scenarios import load_scenario
    from walkassist.cosim.fmi.description import describe_fmu

    system = load_scenario("paper-flat-16", fmu_dir=paper_fmus)
    plan = plan_coupling(system, {c.name: describe_fmu(c.source) for c in system.components})
    # the walker's wheel torques depend directly on K_r, K_l: it steps after the
    # controller; nothing else feeds through, so there is no loop
    assert plan.order == ("human", "controller", "walker")
    assert plan.loops == () and plan.undeclared_loops == ()


def test_jacobi_and_a_slower_controller_through_the_real_fmus(paper_fmus):
    from dataclasses import replace

    import numpy as np

    from walkassist.app.scenarios import load_scenario

    # Jacobi (not what the README's figures are for): 0.13 degree off, measured
    _assert_reached(run_scenario("paper-flat-16", fmu_dir=paper_fmus, algorithm="jacobi"),
                    heading=math.radians(0.2))
    # multirate: the controller steps every 10th communication step (0.1 s, its period)
    system = load_scenario("paper-flat-16", fmu_dir=paper_fmus)
    system = replace(system, components=tuple(
        replace(c, step_multiple=10) if c.name == "controller" else c
        for c in system.components))
    r = run_walkassist(system, record=True)
    # done comes at one of the controller's 0.1 s steps, predicted a step ahead while the
    # master stops at the next 0.01 s point: up to 1.5 steps of travel (15 cm) short
    # (11.4 cm measured with the converged plans of issue 25, 4.3 cm before)
    assert r.stop_reason == "stop_signal" and r.goal_error_position < 0.16
    k = r.recording.signal("controller.K_r")[1:]
    blocks = k[: len(k) // 10 * 10].reshape(-1, 10)
    assert np.all(blocks == blocks[:, :1])           # held between its steps
    assert len(np.unique(blocks[:, 0])) > 10          # and it does re-plan


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_initial_outputs_reach_the_connected_inputs(algorithm, paper_fmus):
    # pythonfmu FMUs calculate their outputs on leaving initialisation: the master must
    # still hand them on, so the values at t = 0 agree across every connection.
    r = run_scenario("paper-flat-10", fmu_dir=paper_fmus, algorithm=algorithm,
                     stop_time=0.05, record=True)
    rec = r.recording
    assert rec["human.F"][0] == pytest.approx(10.0)
    for consumer in ("walker.F", "controller.F"):
        assert rec[consumer][0] == rec["human.F"][0]
    for name in ("x", "y", "theta", "v"):
        assert rec[f"controller.{name}"][0] == rec[f"walker.{name}"][0]


def test_a_run_in_a_thread_leaves_a_clean_exit(paper_fmus, tmp_path):
    """PythonFMU 0.7's binaries freed their interpreter state twice at process exit
    after a run in a thread other than the main one (as in a Dask worker): the process
    aborted with "free(): corrupted unsorted chunks". The slave releases it on close."""
    import os
    import subprocess
    import sys

    script = (
        "import threading\n"
        "from walkassist.app import run_scenario\n"
        "def run():\n"
        f"    run_scenario('paper-flat-16', fmu_dir={str(paper_fmus)!r}, stop_time=0.2)\n"
        "thread = threading.Thread(target=run)\n"
        "thread.start()\n"
        "thread.join()\n"
        "print('ran')\n")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    out, err = tmp_path / "out.txt", tmp_path / "err.txt"
    for _ in range(2):  # the abort came at every exit; twice leaves no doubt
        # to files: with pipes the heap is laid out so that the double free goes unseen
        with open(out, "w") as stdout, open(err, "w") as stderr:
            done = subprocess.run([sys.executable, "-c", script], stdout=stdout,
                                  stderr=stderr, timeout=120, env=env)
        errors = err.read_text()
        assert out.read_text().strip() == "ran", errors
        assert done.returncode == 0 and "corrupted" not in errors, errors[-500:]


def test_sensor_lag_scenario_delays_the_controllers_force_exactly(paper_fmus, tmp_path):
    out = tmp_path / "lag.mcap"
    with McapObserver(out, command_line=["test"]) as obs:
        run_scenario("paper-flat-10-sensor-lag", fmu_dir=paper_fmus, stop_time=2.0,
                     observers=[obs])
    run = load_run(out)
    human, sensed = run["human.F"], run["controller.F"]
    assert len(human) == 201
    # 80 ms = 8 steps; the walker feels the push at once, the controller 8 steps late
    assert (sensed[8:] == human[:-8]).all() and (sensed[:8] == human[0]).all()
    assert (run["walker.F"] == human).all()
    provenance = run.metadata["walkassist.provenance"]
    assert json.loads(provenance["manipulators"])[0]["delay"] == 0.08
    with open(out, "rb") as f:
        logs = [json.loads(m.data)["message"] for _s, _c, m in
                make_reader(f).iter_messages(topics=["/log"])]
    assert "started force-sensor (delay on controller.F)" in logs


def test_user_stops_scenario_takes_the_push_away_at_3_s(paper_fmus):
    r = run_scenario("user-stops", fmu_dir=paper_fmus, stop_time=4.0, record=True)
    t, walker_f, human_f = (r.recording.time, r.recording.signal("walker.F"),
                            r.recording.signal("human.F"))
    after = t > 3.0 + 1e-9
    assert (walker_f[after] == 0.0).all() and (walker_f[~after] == human_f[~after]).all()
    assert (human_f[after] > 5.0).all()  # the human's own output stays as it was


def test_a_value_out_of_its_declared_bounds_is_bad_input(paper_fmus, capsys):
    """issue 11: the master checks the declared min/max before instantiating (exit 2,
    naming the variable, the value and the bound); every violation at once."""
    status = cli.main(["run", "--scenario", "paper-flat-10", "--fmu-dir", str(paper_fmus),
                       "--no-log", "--param", "walker.m=-25"])
    err = capsys.readouterr().err
    assert status == 2
    assert "walker.m: value -25 is below the minimum 0.0" in err
    status = cli.main(["run", "--scenario", "paper-flat-10", "--fmu-dir", str(paper_fmus),
                       "--no-log", "--param", "walker.m=-25", "--param", "walker.slope_type=7",
                       "--param", "controller.objective=-1"])
    err = capsys.readouterr().err
    assert status == 2 and "3 values out of their declared bounds" in err
    assert "walker.slope_type: value 7 is above the maximum 2" in err
    assert "controller.objective: value -1 is below the minimum 0" in err


def test_a_value_the_fmu_rejects_at_setup_is_bad_input_with_its_message(paper_fmus, capsys):
    """walker.m = 0 is within the declared min 0, but the walker wants m > 0."""
    status = cli.main(["run", "--scenario", "paper-flat-10", "--fmu-dir", str(paper_fmus),
                       "--no-log", "--param", "walker.m=0"])
    err = capsys.readouterr().err
    assert status == 2
    assert "walker: the FMU rejected a parameter value" in err
    assert "m = 0.0 must be > 0" in err


def test_a_kN_to_N_connection_is_converted_and_the_walker_reaches_the_goal(paper_fmus,
                                                                          tmp_path):
    """A user model that pushes in kN: SSP converts to the walker's N (factor 1000)."""
    ref_model = human_model("c_human_n")
    vs = tuple(dataclasses.replace(x, unit="kN") if x.name == "F" else x
               for x in ref_model.variables)
    kn_model = dataclasses.replace(ref_model, name="c_human_kn", variables=vs,
                                   step=ref_model.step + " V(F) = V(F) / 1000.0;",
                                   init="V(F) = V(f_m) / 1000.0;")
    ref = run_scenario("paper-flat-16", fmu_dir=paper_fmus,
                       replacements={"human": build_fmu(ref_model, tmp_path)}, record=True)
    r = run_scenario("paper-flat-16", fmu_dir=paper_fmus,
                     replacements={"human": build_fmu(kn_model, tmp_path)}, record=True)
    _assert_reached(r)
    assert any("human.F -> walker.F: kN converted to N (x 1000)" in w for w in r.warnings)
    assert r.recording.signal("human.F")[-1] == pytest.approx(
        ref.recording.signal("human.F")[-1] / 1000.0, rel=1e-12)
    assert_allclose(r.recording.signal("walker.F"), ref.recording.signal("walker.F"),
                    rtol=1e-12)
    assert r.final["walker.x"] == pytest.approx(ref.final["walker.x"], rel=1e-9, abs=1e-9)


def test_exported_ssp_validates_against_the_ssp_schemas_with_its_units(paper_fmus, tmp_path,
                                                                      capsys):
    import zipfile

    from lxml import etree

    out = tmp_path / "flat6.ssp"
    assert cli.main(["export-ssp", "--scenario", "paper-flat-6", "--fmu-dir", str(paper_fmus),
                     str(out)]) == 0
    schema = Path(fmpy.ssp.__file__).parent / "schema"
    with zipfile.ZipFile(out) as zf:
        docs = {n: etree.fromstring(zf.read(n)) for n in zf.namelist()
                if n.endswith((".ssd", ".ssv"))}
    assert set(docs) == {"SystemStructure.ssd", "resources/paper-flat-6.ssv"}
    ssc = "{http://ssp-standard.org/SSP1/SystemStructureCommon}"
    for name, doc in docs.items():
        xsd = etree.XMLSchema(etree.parse(str(schema / (
            "SystemStructureDescription.xsd" if name.endswith(".ssd")
            else "SystemStructureParameterValues.xsd"))))
        assert xsd.validate(doc), (name, xsd.error_log)
        used = {e.get("unit") for e in doc.iter() if e.get("unit")}
        declared = {u.get("name"): u.find(f"{ssc}BaseUnit") for u in doc.iter(f"{ssc}Unit")}
        assert used and used <= set(declared), (name, used - set(declared))
        assert all(b is not None for b in declared.values())
    units = {u.get("name"): dict(u.find(f"{ssc}BaseUnit").attrib)
             for u in docs["SystemStructure.ssd"].iter(f"{ssc}Unit")}
    assert units["N"] == {"kg": "1", "m": "1", "s": "-2"}
    assert units["rad"] == {"rad": "1"}
    # and it runs
    assert cli.main(["run", str(out), "--no-log", "--stop-time", "0.5", "--json"]) == 0


def test_default_fmu_dir_order(tmp_path, monkeypatch, paper_fmus):
    from walkassist.app.scenarios import default_fmu_dir, load_scenario
    from walkassist.fmu_build.cache import cache_key, cache_root

    # an empty folder, no $WALKASSIST_FMU_DIR: the user cache (here already filled)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("WALKASSIST_FMU_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    cache_root().mkdir(parents=True)
    (cache_root() / cache_key()).symlink_to(paper_fmus, target_is_directory=True)
    assert default_fmu_dir() == cache_root() / cache_key()
    walker = next(c for c in load_scenario("paper-flat-16").components if c.name == "walker")
    assert walker.source == str((cache_root() / cache_key() / "walker.fmu").resolve())
    # a checkout's ./build/fmus comes before the cache, $WALKASSIST_FMU_DIR before both
    (tmp_path / "build" / "fmus").mkdir(parents=True)
    assert default_fmu_dir() == Path("build", "fmus")
    monkeypatch.setenv("WALKASSIST_FMU_DIR", str(tmp_path / "elsewhere"))
    assert default_fmu_dir() == tmp_path / "elsewhere"


def test_the_user_stops_pushing_by_a_timed_event_on_the_command_line(paper_fmus, tmp_path):
    # the issue's own example: f_m is tunable, the event holds from the step at 3.0 s
    out = tmp_path / "stops.mcap"
    assert cli.main(["run", "--scenario", "paper-flat-16", "--fmu-dir", str(paper_fmus),
                     "--at", "3.0:human.f_m=0", "--stop-time", "4.0", "--no-progress",
                     "-o", str(out)]) == 0
    run = load_run(out)
    t, F = run.time("human"), run["human.F"]
    before, after = t <= 3.0 + 1e-9, t > 3.0 + 1e-9
    assert_allclose(F[before], 16.0 * (1 + 0.2 * np.sin(math.pi * t[before] / 2)),
                    atol=1e-9)
    assert after.sum() == 100 and not F[after].any()
