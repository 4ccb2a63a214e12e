"""app/cli_run.py, cli_scenarios.py, cli_export.py: the subcommands end to end."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from cfmu import build_fmu
from cosim_fixtures import coupled_linear_system, linear_model, fmu_dir, linear_fmus  # noqa: F401 (fixtures)
from walkassist import cli
from walkassist.cosim import run_system
from walkassist.app.scenarios import SCENARIOS
from walkassist.cosim.system import write_ssd


@pytest.fixture()
def ssd(tmp_path, linear_fmus):
    path = tmp_path / "SystemStructure.ssd"
    write_ssd(coupled_linear_system(*linear_fmus), path, inline_parameters=True)
    return path


def test_scenarios_lists_one_line_each(capsys):
    assert cli.main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(SCENARIOS)
    assert all(len(line.split()) > 3 for line in lines)


def test_run_json_summary_with_options(capsys, ssd, linear_fmus):
    status = cli.main(["run", str(ssd), "--no-log", "--json", "--algorithm", "jacobi",
                       "--step", "0.02", "--stop-time", "0.5", "--param", "A.x0=2"])
    out = capsys.readouterr().out
    assert status == 0
    summary = json.loads(out)
    assert summary["algorithm"] == "jacobi" and summary["n_steps"] == 25
    assert summary["end_time"] == pytest.approx(0.5) and summary["recording"] is None
    system = coupled_linear_system(*linear_fmus, step_size=0.02, stop_time=0.5,
                                   algorithm="jacobi")
    ref = run_system(system, parameters={"A.x0": 2.0})
    assert summary["wall_time"] > 0 and summary["real_time_factor"] > 0
    assert ref.n_steps == 25
    # the parameter reached the FMU: A starts at 2 instead of 1
    assert run_system(system).final["A.y"] != ref.final["A.y"]


def test_run_logs_to_mcap_by_default(capsys, ssd, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", str(ssd), "--stop-time", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "real-time factor" in out
    recs = list((tmp_path / "runs").glob("SystemStructure-*.mcap"))
    assert len(recs) == 1 and f"recording: runs/{recs[0].name}" in out
    with open(recs[0], "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/A", "/B"} <= topics


def test_replace_with_fmi3_fmu(capsys, ssd, fmu_dir):
    fmi3 = build_fmu(linear_model("lin3_cli", fmi_version=3), fmu_dir)
    assert cli.main(["run", str(ssd), "--no-log", "--json"]) == 0
    ref = json.loads(capsys.readouterr().out)
    assert cli.main(["run", str(ssd), "--no-log", "--json", "--replace", f"B={fmi3}",
                     "--param", "B.a=-3", "--param", "B.b=1"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["n_steps"] == ref["n_steps"]


def test_bad_replace_and_param(capsys, ssd):
    assert cli.main(["run", str(ssd), "--no-log", "--replace", "nobody=x.fmu"]) == 2
    assert "no component nobody" in capsys.readouterr().err
    assert cli.main(["run", str(ssd), "--no-log", "--param", "A.nope=1"]) == 2
    assert "A.nope: unknown variable" in capsys.readouterr().err
    assert cli.main(["run", str(ssd), "--no-log", "--param", "A.x0=abc"]) == 2
    assert "A.x0: 'abc' is not a Real value" in capsys.readouterr().err


def test_export_without_fmus_is_bad_input(capsys, tmp_path):
    status = cli.main(["export-ssp", "--scenario", "paper-flat-6", "--fmu-dir", str(tmp_path),
                       str(tmp_path / "out.ssp")])
    err = capsys.readouterr().err
    assert status == 2 and "walker: FMU not found" in err and "Traceback" not in err
    assert not (tmp_path / "out.ssp").exists()


def test_log_options_reach_the_recording(capsys, ssd, tmp_path):
    """--log-digits: 3 digits, or every double exactly; bad values are bad input (2)."""
    def last_a(*options):
        out = tmp_path / "r.mcap"
        assert cli.main(["run", str(ssd), "--stop-time", "0.3", "--out", str(out),
                         "--no-progress", *options]) == 0
        with open(out, "rb") as f:
            rows = [json.loads(m.data) for _, c, m in make_reader(f).iter_messages()
                    if c.topic == "/A"]
        return [v for k, v in rows[-1].items() if k != "t" and type(v) is float]

    rounded = last_a("--log-digits", "3", "--log-zstd-level", "9",
                     "--log-wall-clock", "omit")
    exact = last_a("--log-digits", "exact")
    assert rounded and all(float(f"{v:.3g}") == v for v in rounded)
    assert any(float(f"{v:.3g}") != v for v in exact)
    assert rounded == [float(f"{v:.3g}") for v in exact]
    capsys.readouterr()
    for bad in (["--log-digits", "0"], ["--log-digits", "x"]):  # argparse: exit 2
        with pytest.raises(SystemExit) as exit_info:
            cli.main(["run", str(ssd), "--out", str(tmp_path / "bad.mcap"), *bad])
        assert exit_info.value.code == 2
        assert "--log-digits" in capsys.readouterr().err
    assert cli.main(["run", str(ssd), "--out", str(tmp_path / "bad.mcap"),
                     "--log-zstd-level", "23"]) == 2
    assert "zstd level 23" in capsys.readouterr().err
