"""FMUs in one process: side by side, many times, after errors, without the checkout.

Each scenario runs in a subprocess so that a crash (pythonfmu's loader is C++) fails the
test instead of killing the test session.
"""

from __future__ import annotations

from fmu_support import fmu_paths, fmu_run  # noqa: F401  (fixtures)

import json
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _run(script: str, tmp_path: Path, *, env_extra=None) -> subprocess.CompletedProcess:
    path = tmp_path / "scenario.py"
    path.write_text(textwrap.dedent(script))
    env = {"PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"}
    env.update(env_extra or {})
    return subprocess.run([sys.executable, str(path)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)


_DRIVER = """
    import gc, json, math, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    def open_fmu(path, name):
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate()
        vr = {v.name: v.valueReference for v in md.modelVariables}
        return fmu, vr

    def start(fmu):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
"""


def test_two_fmus_side_by_side_do_not_share_modules(fmu_paths, tmp_path):
    script = _DRIVER + f"""
    walker, wvr = open_fmu({str(fmu_paths['walker'])!r}, "walker")
    human, hvr = open_fmu({str(fmu_paths['human_speed'])!r}, "human")
    start(walker); start(human)
    t = 0.0
    for _ in range(300):
        v = walker.getReal([wvr["v"]])[0]
        human.setReal([hvr["v"]], [v])
        walker.setReal([wvr["F"], wvr["K_r"], wvr["K_l"]],
                       [human.getReal([hvr["F"]])[0], 0.03, 0.03])
        walker.doStep(t, 0.01); human.doStep(t, 0.01); t += 0.01
    packages = sorted({{m.split(".")[0] for m in sys.modules if m.startswith("walkassist_")}})
    base_files = sorted({{m.__file__ for n, m in sys.modules.items()
                         if n.endswith(".fmu_build.slaves.base")}})
    print(json.dumps({{"packages": packages, "base_files": base_files,
                      "v": walker.getReal([wvr["v"]])[0],
                      "F": human.getReal([hvr["F"]])[0],
                      "checkout": "walkassist" in sys.modules}}))
    """
    out = _run(script, tmp_path, env_extra={"PYTHONPATH": ""})
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(res["packages"]) == 2
    assert any(p.startswith("walkassist_walker_") for p in res["packages"])
    assert any(p.startswith("walkassist_human_speed_") for p in res["packages"])
    assert len(res["base_files"]) == 2  # each FMU imported its own copy
    assert 0.0 < res["F"] and 0.5 < res["v"] < 1.5  # a real closed loop ran


def test_fmus_run_without_the_checkout(fmu_paths, tmp_path):
    """The checkout's walkassist cannot be imported at all: the FMUs still run."""
    script = """
    import importlib.abc, sys
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "walkassist" or name.startswith("walkassist."):
                raise ImportError("the checkout's walkassist must not be imported: " + name)
            return None
    sys.meta_path.insert(0, Block())
    """ + _DRIVER + f"""
    for path in {[str(p) for p in fmu_paths.values()]!r}:
        fmu, vr = open_fmu(path, "x")
        start(fmu)
        for k in range(10):
            fmu.doStep(0.01 * k, 0.01)
        fmu.terminate(); fmu.freeInstance()
    source_dirs = {[str(REPO / d) + "/" for d in ("walkassist", "models", "fmu_build", "cosim", "analysis")]!r}
    leaked = sorted(n for n, m in sys.modules.items()
                    if any((getattr(m, "__file__", None) or "").startswith(d) for d in source_dirs))
    print(json.dumps({{"leaked": leaked, "walkassist": "walkassist" in sys.modules}}),
          flush=True)
    # pythonfmu's finalizePythonInterpreter (run by the dynamic loader at exit) reads a
    # block its own static destructors freed (valgrind: "Invalid read of size 4 ... 8
    # bytes inside a block of size 128 free'd", with the FMUs of before the real-time
    # planner too); with four FMUs' runtimes in one process that aborts now and then
    # ("corrupted double-linked list"), depending on the heap's layout. Not what this
    # test is about: leave without the exit handlers.
    import os
    os._exit(0)
    """
    out = _run(script, tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res == {"leaked": [], "walkassist": False}


def test_many_instances_and_errors_in_one_process(fmu_paths, tmp_path):
    """pythonfmu 0.7 reference-count bugs (see fmu_build/slaves/base.py) stay covered."""
    script = _DRIVER + f"""
    paths = {{k: v for k, v in {dict((k, str(v)) for k, v in fmu_paths.items())!r}.items()}}
    failures = 0
    for k in range(6):
        for name, path in sorted(paths.items()):
            fmu, vr = open_fmu(path, f"{{name}}{{k}}")
            try:
                if k % 3 == 0:
                    fmu.setupExperiment(startTime=0.0); fmu.enterInitializationMode()
                    first_real = next(n for n in vr if n not in ("slope_type", "slope_table"))
                    fmu.setReal([vr[first_real]], [float("nan")])
                elif k % 3 == 1:
                    start(fmu); fmu.doStep(0.0, 0.0)
                else:
                    start(fmu); fmu.doStep(0.0, 0.01)
            except FMICallException:
                failures += 1
            fmu.terminate(); fmu.freeInstance()
            if k % 2 == 0:
                gc.collect()
    gc.collect()
    print(json.dumps({{"failures": failures}}))
    """
    out = _run(script, tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    n = len(fmu_paths)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"failures": 4 * n}
