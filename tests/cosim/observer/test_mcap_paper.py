"""The MCAP recording of a real paper run: ``walkassist run`` (in a subprocess) with
the project's own FMUs on the paper's hill, read back with the ``mcap`` reader and with
@mcap/core, checked against the schemas and the shipped layout, and a run killed with
SIGKILL half way, recovered with ``walkassist recover``.
"""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest
from mcap.reader import make_reader

from walkassist.app.visualisation import WALL_CLOCK_VARIABLES, walk_assist_logger
from walkassist.recording.recover import scan

import mcap_npm
from crash import sigkill
from mcap_checks import check_layout_resolves, python_view, validate_recording

SCENARIO = "paper-slope-16"
STOP_TIME = 4.0  # [s] of the recorded run; the killed one runs to the goal
COMPONENTS = ("/walker", "/human", "/controller")


def _walkassist(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "walkassist.cli", *args],
                          capture_output=True, text=True, **kwargs)


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper-fmus")
    done = _walkassist("build", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def paper_run(fmu_dir, tmp_path_factory):
    path = tmp_path_factory.mktemp("paper-run") / f"{SCENARIO}.mcap"
    done = _walkassist("run", "--scenario", SCENARIO, "--fmu-dir", str(fmu_dir),
                       "--stop-time", str(STOP_TIME), "--out", str(path), "--json",
                       "--no-progress")
    assert done.returncode == 0, done.stderr
    return path, json.loads(done.stdout)


def _messages(path):
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def _without_wall_clock(messages):
    """Messages with the wall-clock variables taken out (they differ between runs)."""
    drop = {}
    for name in WALL_CLOCK_VARIABLES:
        comp, var = name.split(".", 1)
        drop.setdefault(f"/{comp}", set()).add(var)
    out = []
    for topic, t, data in messages:
        if topic in drop:
            row = json.loads(data)
            data = json.dumps({k: v for k, v in row.items() if k not in drop[topic]})
        out.append((topic, t, data))
    return out


def test_counts_schemas_and_foxglove_schemas(paper_run):
    mcap_npm.install()
    path, summary = paper_run
    counts = validate_recording(path)
    steps = round(STOP_TIME / 0.01)
    for topic in COMPONENTS:
        assert counts[topic] == steps + 1
    assert {"/tf", "/walker/pose", "/walker/user_force", "/controller/plan", "/scene",
            "/log"} <= set(counts)
    assert summary["recording"] == str(path)


def test_walker_climbs_the_hill_in_the_recording(paper_run):
    path, _ = paper_run
    walker = [json.loads(d) for t, _, d in _messages(path) if t == "/walker"]
    tfs = [json.loads(d) for t, _, d in _messages(path) if t == "/tf"]
    assert max(r["alpha"] for r in walker) > 0.01  # on the slope
    last = walker[-1]
    tf = tfs[-1]
    assert tf["translation"]["z"] == pytest.approx(last["z"], rel=1e-6, abs=1e-9)


def test_plan_preview_changes_only_at_replans_and_matches_the_plan_topic(paper_run):
    """The controller's preview is the whole current plan: it changes when
    ``replan_count`` does and is then the poses of that step's ``/controller/plan``."""
    path, _ = paper_run
    messages = _messages(path)
    rows = [json.loads(d) for t, _, d in messages if t == "/controller"]
    plans = {lt: json.loads(d) for t, lt, d in messages if t == "/controller/plan"}
    keys = [f"plan_{q}_{i}" for q in ("x", "y", "theta") for i in range(10)]
    changes = 0
    for before, after in zip(rows, rows[1:]):
        moved = [after[k] for k in keys] != [before[k] for k in keys]
        assert moved <= (after["replan_count"] != before["replan_count"]), after["t"]
        changes += moved
    assert changes >= 3
    for lt, plan in plans.items():
        row = next(r for r in rows if round(r["t"] * 1e9) == lt)
        xs = [p["position"]["x"] for p in plan["poses"]]
        assert xs == pytest.approx([row[f"plan_x_{i}"] for i in range(10)], abs=1e-5)


def test_layout_resolves_in_a_paper_run(paper_run):
    path, _ = paper_run
    assert check_layout_resolves(path) >= 20


def test_mcap_core_reads_a_paper_run(paper_run):
    mcap_npm.install()
    path, _ = paper_run
    result = json.loads(mcap_npm.node("read_mcap.js", str(path)))
    expected = python_view(path)
    for mode in ("indexed", "streaming"):
        assert result[mode]["topics"] == expected, mode
    assert result["streaming"]["done"] is True


def test_provenance_of_a_paper_run(paper_run, fmu_dir):
    path, _ = paper_run
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    prov = meta["walkassist.provenance"]
    for name in ("walker", "controller"):
        fmu = fmu_dir / f"{name}.fmu"
        assert prov[f"fmu.{name}.sha256"] == hashlib.sha256(fmu.read_bytes()).hexdigest()
    assert prov["scenario"] == SCENARIO
    argv = json.loads(prov["command_line"])
    assert argv[:4] == ["walkassist", "run", "--scenario", SCENARIO]
    params = {k: json.loads(v) for k, v in meta["walkassist.parameters"].items()}
    assert params["walker.slope_type"] != 0


def _connections(fmu_dir):
    from walkassist.app.scenarios import load_scenario

    return [str(c) for c in load_scenario(SCENARIO, fmu_dir=fmu_dir).connections]


def test_provenance_has_the_coupling_of_a_gauss_seidel_run(paper_run, fmu_dir):
    path, _ = paper_run
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    prov = meta["walkassist.provenance"]
    assert "--algorithm" not in json.loads(prov["command_line"])  # the system's default
    assert prov["algorithm"] == "gauss-seidel"
    # the walker's torques feed through from K_r, K_l: it steps after the controller
    assert json.loads(prov["coupling_order"]) == ["human", "controller", "walker"]
    connections = json.loads(prov["connections"])
    assert connections == _connections(fmu_dir)
    assert "controller.K_r -> walker.K_r" in connections and len(connections) == 11


@pytest.fixture(scope="module")
def jacobi_run(fmu_dir, tmp_path_factory):
    """A short Jacobi run through the API (no command line to tell the algorithm),
    with the components as the observers saw them."""
    from walkassist.app import run_scenario
    from walkassist.cosim.observer import Observer

    class Components(Observer):
        def simulation_initialized(self, view, time_ns):
            self.components = dict(view.components)

    seen = Components()
    path = tmp_path_factory.mktemp("jacobi-run") / f"{SCENARIO}-jacobi.mcap"
    run_scenario(SCENARIO, fmu_dir=fmu_dir, stop_time=0.2, algorithm="jacobi",
                 observers=(walk_assist_logger(path, command_line=["pytest"]), seen))
    return path, seen.components


def test_provenance_has_the_coupling_of_a_jacobi_run(jacobi_run, fmu_dir):
    path, _ = jacobi_run
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    prov = meta["walkassist.provenance"]
    assert prov["algorithm"] == "jacobi"
    # Jacobi steps the components in the system's order, all on the step before's outputs
    assert json.loads(prov["coupling_order"]) == ["walker", "human", "controller"]
    assert json.loads(prov["connections"]) == _connections(fmu_dir)


_FIELDS = ("type", "causality", "variability", "unit", "description", "start")


def _full_record(comp) -> str:
    """``walkassist.components`` of ``comp`` as the logger wrote it before the record
    was lean: every field of every variable (None left out) but the logged variables'
    descriptions."""
    variables = []
    for v in comp.variables:
        record = {"name": v.name, **{k: getattr(v, k) for k in _FIELDS}}
        if v.causality in ("input", "output", "local"):
            record["description"] = None
        variables.append({k: x for k, x in record.items() if x is not None})
    return json.dumps({"fmu_path": comp.fmu_path, "model_name": comp.model_name,
                       "fmi_version": comp.fmi_version, "guid": comp.guid,
                       "generation_tool": comp.generation_tool, "variables": variables})


def test_lean_components_record_reads_back_whole(jacobi_run):
    """The lean record with the channel schemas gives every field the FMUs declare, and
    the same inputs and parameter start values as the full record of before."""
    from dataclasses import replace

    from walkassist.recording.reader import load_run

    path, components = jacobi_run
    run = load_run(path)
    lean = run.metadata["walkassist.components"]
    full = {name: _full_record(comp) for name, comp in components.items()}
    assert sum(map(len, lean.values())) < 0.7 * sum(map(len, full.values()))
    assert '"unit":null' in lean["controller"]  # plan_cost has no unit: the schema says "1"
    for name, comp in components.items():
        assert run.declared(name) == [
            {"name": v.name, **{k: getattr(v, k) for k in _FIELDS
                                if getattr(v, k) is not None}}
            for v in comp.variables]
        # a component not loaded: its channel schema is read all the same
        assert load_run(path, components=("walker",)).declared(name) == run.declared(name)
    # without the step messages' schemas and the applied values, the inputs and the
    # parameters come from the components record alone
    assert {len(run.inputs(name)) for name in components} == {0, 3, 8}
    for record in (lean, full):
        bare = replace(run, components={}, metadata={"walkassist.components": record})
        for name, comp in components.items():
            assert bare.inputs(name) == run.inputs(name) == tuple(
                v.name for v in comp.variables if v.causality == "input")
            for v in comp.variables:
                if v.causality == "parameter":
                    assert v.start is not None
                    assert bare.parameter(f"{name}.{v.name}") == v.start


def test_sigkill_of_walkassist_run_then_recover(paper_run, fmu_dir, tmp_path):
    broken = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "walkassist.cli", "run", "--scenario",
                             SCENARIO, "--fmu-dir", str(fmu_dir), "--out", str(broken),
                             "--no-progress"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    seen_ns = -1
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if broken.exists() and broken.stat().st_size > 8:  # header on disk
                found = scan(broken)
                times = [r.log_time for r in found.records if hasattr(r, "log_time")]
                if found.chunks >= 4:  # init plus three simulated seconds on disk
                    seen_ns = max(times)
                    break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it was killed"
    finally:
        sigkill(proc)
    assert proc.returncode == -signal.SIGKILL and seen_ns >= 2_000_000_000
    fixed = tmp_path / "fixed.mcap"
    done = _walkassist("recover", str(broken), str(fixed))
    assert done.returncode == 0, done.stderr
    got = _messages(fixed)
    # every step up to what was on disk at the kill, for every component
    for topic in COMPONENTS:
        times = [t for tp, t, _ in got if tp == topic]
        assert times[:seen_ns // 10_000_000 + 1] == list(range(0, seen_ns + 1, 10_000_000))
    # and the same data as the undisturbed run, up to its stop time
    limit = min(seen_ns, round(STOP_TIME * 1e9))
    ref = [m for m in _messages(paper_run[0]) if m[1] <= limit and m[0] != "/log"]
    kept = [m for m in got if m[1] <= limit and m[0] != "/log"]
    assert Counter(_without_wall_clock(kept)) == Counter(_without_wall_clock(ref))


def test_provenance_has_the_step_multiples_and_the_loops(paper_run):
    path, _ = paper_run
    with open(path, "rb") as f:
        prov = {m.name: m.metadata for m in make_reader(f).iter_metadata()}[
            "walkassist.provenance"]
    assert json.loads(prov["step_multiples"]) == {"walker": 1, "human": 1, "controller": 1}
    # no feedthrough cycle in the paper's system: nothing to iterate
    assert json.loads(prov["algebraic_loops"]) == {"loops": [], "iterated": False}
