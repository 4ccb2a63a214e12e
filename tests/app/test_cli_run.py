"""app/cli_run.py, cli_scenarios.py, cli_export.py: the subcommands end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from numpy.testing import assert_allclose

from cfmu import build_fmu
from cosim_fixtures import coupled_linear_system, linear_model, fmu_dir, linear_fmus  # noqa: F401 (fixtures)
from walkassist import cli
from walkassist.app.scenarios import SCENARIOS
from walkassist.cosim.ssp.writer import write_ssd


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


def _recorded(path):
    """The run's own recording: metadata records, and each topic's rows."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        rows = {}
        for _, c, m in reader.iter_messages():
            rows.setdefault(c.topic, []).append(json.loads(m.data))
    return metadata, rows


def _linear_pair(n_steps, h, *, algorithm, x0_a=1.0, a_b=-3.0):
    """y_A, y_B of the coupled pair of ``coupled_linear_system`` (A: x' = -x + 2 u,
    B: x' = a_b x + u), each integrated exactly over a step with its input held:
    Jacobi reads the outputs of t_n, Gauss-Seidel (A first) hands B the new y_A."""
    def zoh(a, b):
        e = math.exp(a * h)
        return e, (e - 1.0) / a * b

    (ea, ga), (eb, gb) = zoh(-1.0, 2.0), zoh(a_b, 1.0)
    ya, yb = [x0_a], [0.0]
    for _ in range(n_steps):
        ya.append(ea * ya[-1] + ga * yb[-1])
        yb.append(eb * yb[-1] + gb * (ya[-2] if algorithm == "jacobi" else ya[-1]))
    return ya, yb


def test_run_json_summary_with_options(capsys, ssd, tmp_path):
    assert cli.main(["run", str(ssd), "--no-log", "--json", "--stop-time", "0.1"]) == 0
    assert json.loads(capsys.readouterr().out)["recording"] is None
    out = tmp_path / "r.mcap"
    status = cli.main(["run", str(ssd), "--out", str(out), "--json", "--algorithm", "jacobi",
                       "--step", "0.02", "--stop-time", "0.5", "--param", "A.x0=2",
                       "--log-digits", "exact"])
    summary = json.loads(capsys.readouterr().out)
    assert status == 0
    assert summary["algorithm"] == "jacobi" and summary["n_steps"] == 25
    assert summary["end_time"] == pytest.approx(0.5) and summary["recording"] == str(out)
    assert summary["wall_time"] > 0 and summary["real_time_factor"] > 0
    # the run's own recording: the parameter, the step and the algorithm it ran with
    metadata, rows = _recorded(out)
    assert metadata["walkassist.parameters"]["A.x0"] == "2.0"
    provenance = metadata["walkassist.provenance"]
    assert provenance["algorithm"] == "jacobi" and provenance["step_size_ns"] == "20000000"
    ya, yb = _linear_pair(25, 0.02, algorithm="jacobi", x0_a=2.0)
    assert_allclose([r["t"] for r in rows["/A"]], np.arange(26) * 0.02, atol=1e-12)
    assert_allclose([r["y"] for r in rows["/A"]], ya, rtol=1e-12, atol=1e-15)
    assert_allclose([r["y"] for r in rows["/B"]], yb, rtol=1e-12, atol=1e-15)


def test_run_logs_to_mcap_by_default(capsys, ssd, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", str(ssd), "--stop-time", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "real-time factor" in out
    recs = list((tmp_path / "runs").glob("SystemStructure-*.mcap"))
    assert len(recs) == 1 and f"recording: runs/{recs[0].name}" in out
    with open(recs[0], "rb") as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        records = {m.name for m in reader.iter_metadata()}
    # a system without the walker's components: its own channels, /log and the metadata
    assert topics == {"/A", "/B", "/log"}
    assert records == {"walkassist.provenance", "walkassist.parameters",
                       "walkassist.components"}


def test_replace_with_fmi3_fmu(capsys, ssd, fmu_dir, tmp_path):
    fmi3 = build_fmu(linear_model("lin3_cli", fmi_version=3), fmu_dir)
    out = tmp_path / "r.mcap"
    assert cli.main(["run", str(ssd), "--out", str(out), "--no-progress", "--log-digits",
                     "exact", "--replace", f"B={fmi3}", "--param", "B.a=-2"]) == 0
    capsys.readouterr()
    metadata, rows = _recorded(out)
    # the recording names the FMI 3.0 FMU for B, and B ran it with B.a = -2
    assert metadata["walkassist.provenance"]["fmu.B"] == str(fmi3)
    declared = json.loads(metadata["walkassist.components"]["B"])
    assert (declared["model_name"], declared["fmi_version"]) == ("lin3_cli", "3.0")
    assert json.loads(metadata["walkassist.components"]["A"])["fmi_version"] == "2.0"
    ya, yb = _linear_pair(100, 0.01, algorithm="gauss-seidel", a_b=-2.0)
    assert_allclose([r["y"] for r in rows["/A"]], ya, rtol=1e-12, atol=1e-15)
    assert_allclose([r["y"] for r in rows["/B"]], yb, rtol=1e-12, atol=1e-15)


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
