"""cosim/fmi/fmi2.py: the FMI 2.0 binding; here its termination semantics, end to end."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import fmu_dir, linear_model  # noqa: F401 (fixtures)
from walkassist import cli
from walkassist.cosim import run_system
from walkassist.cosim.ssp.system import Component, Connection, System, VariableId
from walkassist.cosim.ssp.writer import write_ssd
from walkassist.errors import FMICallError
from walkassist.recording.info import Ending, format_info, run_info


@pytest.fixture(scope="module")
def stopper_system(fmu_dir):
    """S counts time (y = t) and, in the step that passes t_end, discards: with
    ``ask`` = 1 it also reports fmi2Terminated (last successful time t_end); A is driven
    by S.y."""
    stopper = build_fmu(CModel("stopper2", (
        CVar("t_end", causality="parameter", start=0.35),
        CVar("ask", type="Integer", causality="parameter", start=1),
        CVar("y", causality="output", start=0.0)),
        step="if (t + h > V(t_end) + 1e-12) { c->terminated = V(ask); c->time = V(t_end);"
             " V(y) = V(t_end); return fmi2Discard; } V(y) = t + h;",
        dependencies={"y": []}), fmu_dir)
    lin = build_fmu(linear_model("stopper2_lin"), fmu_dir)
    v = VariableId
    return System("stopper", "stopper", (Component("S", str(stopper)), Component("A", str(lin))),
                  (Connection(v("S", "y"), v("A", "u")),), (), stop_time=1.0, step_size=0.1)


def test_terminate_request_ends_the_run_cleanly(stopper_system, tmp_path, capsys):
    ssd = tmp_path / "SystemStructure.ssd"
    write_ssd(stopper_system, ssd, inline_parameters=True)
    out = tmp_path / "run.mcap"
    assert cli.main(["run", str(ssd), "--json", "--no-progress", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["stop_reason"] == "terminated"
    assert summary["end_time"] == pytest.approx(0.35, abs=1e-9)  # the time the FMU asked at
    assert summary["n_steps"] == 4
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None  # closed: summary written
        times = {}
        logs = []
        for _schema, channel, message in reader.iter_messages():
            if channel.topic == "/log":
                logs.append(json.loads(message.data)["message"])
            else:
                times.setdefault(channel.topic, []).append(message.log_time)
    assert times["/S"] == times["/A"] == [0, 100_000_000, 200_000_000, 300_000_000, 350_000_000]
    assert any("asks to terminate the simulation at t = 0.35 s" in m for m in logs)
    assert logs[-1] == "simulation ended (terminated)"
    info = run_info(out)
    assert info.ending is Ending.STOPPED_EARLY and info.stop_reason == "terminated"
    assert "ended:      before the stop time: a component asked to terminate" in \
        format_info(info)


def test_discard_without_terminated_is_a_failed_step(stopper_system, tmp_path, capsys):
    with pytest.raises(FMICallError) as info:
        run_system(stopper_system, parameters={"S.ask": 0})
    assert (info.value.function, info.value.status) == ("fmi2DoStep", "fmi2Discard")
    assert info.value.component == "S" and info.value.time == pytest.approx(0.3)
    ssd = tmp_path / "SystemStructure.ssd"
    write_ssd(stopper_system, ssd, inline_parameters=True)
    assert cli.main(["run", str(ssd), "--no-log", "--param", "S.ask=0"]) == 1
    assert "fmi2DoStep returned discard" in capsys.readouterr().err
