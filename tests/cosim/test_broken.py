"""Broken systems and FMUs through ``walkassist run``: one clear message, the right exit
status, no traceback; a run failing mid-way leaves a readable recording."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import coupled_linear_system, linear_model, fmu_dir, linear_fmus  # noqa: F401 (fixtures)
from walkassist import cli
from walkassist.cosim.ssp.system import Component, Connection, System, VariableId
from walkassist.cosim.ssp.writer import write_ssd

V = VariableId


def _run(capsys, *argv):
    status = cli.main(["run", *map(str, argv)])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return status, captured.out, captured.err


def _ssd(tmp_path, system, name="SystemStructure.ssd"):
    path = tmp_path / name
    write_ssd(system, path)
    return path


@pytest.fixture(scope="module")
def odd_fmus(fmu_dir):
    out = {}
    out["counter"] = build_fmu(CModel("counter", (CVar("n", "Integer", "output", start=0),),
                                      step="V(n) += 1;", dependencies={"n": []}), fmu_dir)
    out["metres"] = build_fmu(CModel("metres", (CVar("y", causality="output", start=1.0,
                                                     unit="m"),),
                                     dependencies={"y": []}), fmu_dir)
    out["newtons"] = build_fmu(CModel("newtons", (CVar("F", causality="input", start=0.0,
                                                       unit="N"),)), fmu_dir)
    out["me_only"] = build_fmu(CModel("me_only", (CVar("y", causality="output"),),
                                      co_simulation=False), fmu_dir)
    out["no_binary"] = build_fmu(CModel("no_binary", (CVar("y", causality="output"),),
                                        binary=False), fmu_dir)
    out["failing"] = build_fmu(CModel("failing", (CVar("y", causality="output", start=0.0),),
                                      step='if (t >= 0.5 - 1e-9) { logerr(c, "motor driver '
                                           'overheated"); return fmi2Error; } V(y) = t + h;',
                                      dependencies={"y": []}), fmu_dir)
    out["nan"] = build_fmu(CModel("nan_source", (CVar("y", causality="output", start=0.0),),
                                  step="V(y) = (t >= 0.3 - 1e-9) ? NAN : 1.0;",
                                  dependencies={"y": []}), fmu_dir)
    bad = fmu_dir / "bad_zip.fmu"
    bad.write_bytes(b"this is not a zip archive")
    out["bad_zip"] = bad
    return out


def _pair(a, b, connections, **kw):
    return System("broken", "broken", (Component("A", str(a)), Component("B", str(b))),
                  tuple(Connection(V(*s.split(".")), V(*e.split("."))) for s, e in connections),
                  stop_time=1.0, step_size=0.1, **kw)


def test_missing_fmu(tmp_path, capsys, linear_fmus):
    path = _ssd(tmp_path, _pair(linear_fmus[0], tmp_path / "nowhere.fmu", [("A.y", "B.u")]))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 2
    assert "nowhere.fmu" in err and "B: FMU not found" in err and len(err.splitlines()) == 1


def test_bad_zip(tmp_path, capsys, linear_fmus, odd_fmus):
    path = _ssd(tmp_path, _pair(linear_fmus[0], odd_fmus["bad_zip"], []))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 2 and "B: not an FMU: the file is not a ZIP archive" in err


def test_unknown_variable(tmp_path, capsys, linear_fmus):
    path = _ssd(tmp_path, _pair(*linear_fmus, [("A.y", "B.speed")]))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 2 and "B.speed: unknown variable" in err
    assert str(path) in err


def test_type_mismatch(tmp_path, capsys, linear_fmus, odd_fmus):
    path = _ssd(tmp_path, _pair(odd_fmus["counter"], linear_fmus[0], [("A.n", "B.u")]))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 2 and "B.u: type mismatch: A.n is Integer, B.u is Real" in err


def test_unit_mismatch(tmp_path, capsys, odd_fmus):
    path = _ssd(tmp_path, _pair(odd_fmus["metres"], odd_fmus["newtons"], [("A.y", "B.F")]))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 2 and "B.F: unit mismatch: A.y is in m, B.F expects N" in err


def test_input_driven_twice(tmp_path, capsys, linear_fmus, odd_fmus):
    system = System("twice", "twice", (Component("A", str(linear_fmus[0])),
                                       Component("B", str(linear_fmus[1])),
                                       Component("C", str(odd_fmus["metres"]))),
                    (Connection(V("A", "y"), V("B", "u")), Connection(V("C", "y"), V("B", "u"))),
                    stop_time=1.0)
    status, _, err = _run(capsys, _ssd(tmp_path, system), "--no-log")
    assert status == 2 and "B.u: input driven twice (by A.y and C.y)" in err


def test_problems_are_gathered_into_one_error(tmp_path, capsys, linear_fmus):
    path = _ssd(tmp_path, _pair(*linear_fmus, [("A.y", "B.speed"), ("A.nope", "B.u")]))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 2 and "2 problems in the system" in err
    assert "B.speed: unknown variable" in err and "A.nope: unknown variable" in err


def test_co_simulation_asked_of_a_model_exchange_only_fmu(tmp_path, capsys, linear_fmus,
                                                           odd_fmus):
    path = _ssd(tmp_path, _pair(linear_fmus[0], odd_fmus["me_only"], []))
    status, _, err = _run(capsys, path, "--no-log", "--implementation", "B=cs")
    assert status == 2
    assert "B: implementation CoSimulation asked for, but the FMU has ModelExchange only" in err


def test_fmu_without_binary_for_this_platform(tmp_path, capsys, linear_fmus, odd_fmus):
    path = _ssd(tmp_path, _pair(linear_fmus[0], odd_fmus["no_binary"], []))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 2 and "no binary for this platform: binaries/linux64/no_binary.so" in err


def test_fmu_erroring_mid_run(tmp_path, capsys, linear_fmus, odd_fmus):
    path = _ssd(tmp_path, _pair(odd_fmus["failing"], linear_fmus[0], [("A.y", "B.u")]))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 1
    assert "A: t=0.5 s: fmi2DoStep returned error: motor driver overheated" in err


def test_nan_output(tmp_path, capsys, linear_fmus, odd_fmus):
    path = _ssd(tmp_path, _pair(odd_fmus["nan"], linear_fmus[0], [("A.y", "B.u")]))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 1
    assert "A.y: t=0.4 s: non-finite value nan on connection A.y -> B.u" in err


def test_failed_run_keeps_its_recording(tmp_path, linear_fmus, odd_fmus):
    # a real process: one line on stderr, exit 1, and the MCAP file is complete
    from mcap.reader import make_reader

    path = _ssd(tmp_path, _pair(odd_fmus["nan"], linear_fmus[0], [("A.y", "B.u")]))
    out = tmp_path / "failed.mcap"
    proc = subprocess.run([sys.executable, "-m", "walkassist.cli", "run", str(path),
                           "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        times = [m.log_time for _, _, m in reader.iter_messages(topics=["/B"])]
    # initial values plus the steps completed before the fault at t = 0.4 s
    assert times[0] == 0 and max(times) == 300_000_000


def test_bad_options(capsys, linear_fmus):
    status, _, err = _run(capsys, "--scenario", "no-such-scenario", "--no-log")
    assert status == 2 and "unknown scenario 'no-such-scenario'" in err
    status, _, err = _run(capsys, "--no-log")
    assert status == 2 and "either --scenario" in err


def test_unconnected_input_without_start_value(tmp_path, capsys, fmu_dir, linear_fmus):
    needy = build_fmu(CModel("needy", (CVar("u", causality="input"),
                                       CVar("y", causality="output", start=0.0)),
                             dependencies={"y": []}), fmu_dir)
    path = _ssd(tmp_path, _pair(linear_fmus[0], needy, []))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 2 and "B.u: unconnected input without a start value" in err
    # a value for it (here from the command line) is enough
    status, _, err = _run(capsys, path, "--no-log", "--param", "B.u=1.5")
    assert status == 0, err


def test_unsupported_fmi_version(tmp_path, capsys, linear_fmus):
    import zipfile
    old = tmp_path / "old.fmu"
    with zipfile.ZipFile(linear_fmus[1]) as src, zipfile.ZipFile(old, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "modelDescription.xml":
                data = data.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"')
            dst.writestr(item, data)
    path = _ssd(tmp_path, _pair(linear_fmus[0], old, []))
    status, _, err = _run(capsys, path, "--no-log")
    assert status == 2 and "B: FMI version 1.0 is not supported (2.0 and 3.0 are)" in err
