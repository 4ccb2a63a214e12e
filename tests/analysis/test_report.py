"""``walkassist analyze``: report, figures, metrics.json, and one-line errors."""

import json
import subprocess
import sys

import matplotlib.image
import pytest
from numpy.testing import assert_allclose

from walkassist import cli
from walkassist.analysis.metrics import compute_metrics
from walkassist.recording.reader import load_run

from images import pixels
from recordings import speed_user_run, write_recording


def _analyze(*argv):
    return subprocess.run([sys.executable, "-m", "walkassist.cli", "analyze", *argv],
                          capture_output=True, text=True)


def test_analyze_writes_report_figures_and_metrics(active_mcap, straight_mcap, tmp_path):
    out = tmp_path / "report"
    assert cli.main(["analyze", str(active_mcap), "--out", str(out),
                     "--compare", str(straight_mcap)]) == 0
    for name in ("path", "states", "inputs", "poles", "compare_path"):
        image = matplotlib.image.imread(out / f"{name}.png")
        assert image.shape[0] > 300 and image.shape[1] > 400, name
        assert image.std() > 0.05, name  # not blank
    # the path coloured by mode (a legend patch holds about 200 pixels of its colour):
    # the active 1.2 m in red, the passive 4 m in green; overlaid, the second run in
    # its own colour
    red, green = pixels(out / "path.png", "tab:red"), pixels(out / "path.png", "tab:green")
    assert red > 400 and green > 1.5 * red
    assert pixels(out / "compare_path.png", "tab:orange") > 400
    data = json.loads((out / "metrics.json").read_text())
    m = data["metrics"]
    assert_allclose(m["energy_injected"], 80.0, atol=1e-9)
    assert m["stability_plant_ok"] is False  # the active segment is flagged
    # no closed-loop user: nothing couples at the communication step (judged below)
    assert m["stability_coupling_rho"] == 0.0
    assert "the coupled map is empty" in (out / "report.md").read_text()
    assert list(data["compare"].values())[0]["time_in_passive"] == pytest.approx(6.0)
    report = (out / "report.md").read_text()
    assert "![path](path.png)" in report and "![compare](compare_path.png)" in report
    # the table shows the numbers of metrics.json
    assert "| `energy_injected` | J | 80 | 0 |" in report
    assert "| `distance_in_active` | m | 1.2 | 0 |" in report
    assert "**flagged**" in report and "FLAGGED" in report


def test_metrics_json_matches_compute_metrics(straight_mcap, tmp_path):
    assert cli.main(["analyze", str(straight_mcap), "--out", str(tmp_path / "r")]) == 0
    # passive all the way: a green path, nothing red
    path = tmp_path / "r" / "path.png"
    assert pixels(path, "tab:green") > 1000 and pixels(path, "tab:red") == 0
    data = json.loads((tmp_path / "r" / "metrics.json").read_text())["metrics"]
    direct = compute_metrics(load_run(straight_mcap))
    for key, value in direct.items():
        if isinstance(value, float) and value != value:
            assert data[key] is None, key
        else:
            assert data[key] == pytest.approx(value), key


def test_default_output_folder_is_next_to_the_run(straight_mcap):
    out = _analyze(str(straight_mcap))
    assert out.returncode == 0, out.stderr
    assert "straight-report/report.md" in out.stdout
    assert (straight_mcap.parent / "straight-report" / "report.md").is_file()


@pytest.mark.parametrize("case, message", [
    ("missing", "no such file"),
    ("not_mcap", "not an MCAP file"),
    ("other_tool", "not a walkassist recording: no messages on /walker"),
])
def test_bad_input_is_one_line_and_exit_status_2(tmp_path, case, message):
    path = tmp_path / "x.mcap"
    if case == "not_mcap":
        path.write_bytes(b"PK\x03\x04 a zip, not a recording")
    elif case == "other_tool":
        from mcap.writer import Writer

        with open(path, "wb") as f:
            w = Writer(f)
            w.start()
            cid = w.register_channel("/camera", "json", 0)
            w.add_message(cid, log_time=0, publish_time=0, data=b"{}")
            w.finish()
    out = _analyze(str(path), "--out", str(tmp_path / "o"))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in out.stderr
    assert lines[0].startswith("walkassist analyze: error: ")


@pytest.mark.parametrize("dt, ok", [(0.1, True), (1.0, False)])
def test_coupling_verdict_of_a_closed_loop_user(tmp_path, dt, ok):
    # the speed-keeping user and the walker: stable up to a step of 0.79 s
    # (test_stability.py derives it in closed form)
    rows, metadata = speed_user_run(dt=dt)
    path = write_recording(tmp_path / "r.mcap", rows, metadata=metadata)
    assert cli.main(["analyze", str(path), "--out", str(tmp_path / "r")]) == 0
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())["metrics"]
    assert m["stability_coupling_ok"] is ok
    assert_allclose(m["stability_max_stable_step"], 0.79, atol=0.005)
    assert (m["stability_coupling_rho"] > 1.0) is not ok
