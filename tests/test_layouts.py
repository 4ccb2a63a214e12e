"""docs/foxglove/: the shipped Foxglove/Lichtblick layouts, checked in structure (no viewer
runs here): written by their generator, titled for both viewers, legends beside the
plots, a 3D camera across the slope, every message path resolving in a real recording.
How they look in a viewer: ``make viewer-check`` (tools/viewer_check/)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

import mcap_checks
from live_support import paper_fmu_dir  # noqa: F401 (fixture)
from walkassist.app import run_scenario
from walkassist.app.visualisation import walk_assist_logger

FOLDER = Path(__file__).resolve().parents[1] / "docs" / "foxglove"
NAMES = ("walkassist-layout.json", "walkassist-live-layout.json")


def _generator():
    spec = importlib.util.spec_from_file_location("layouts", FOLDER / "layouts.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _layout(name):
    return json.loads((FOLDER / name).read_text())


@pytest.mark.parametrize("name", NAMES)
def test_files_are_what_the_generator_writes(name):
    assert (FOLDER / name).read_text() == _generator().text(name), (
        "run python docs/foxglove/layouts.py")


@pytest.mark.parametrize("name", NAMES)
def test_every_panel_has_a_title_for_both_viewers(name):
    configs = _layout(name)["configById"]
    titles = []
    for pid, config in configs.items():
        assert config["foxglovePanelTitle"] == config["lichtblickPanelTitle"], pid
        assert config["foxglovePanelTitle"].strip(), pid
        assert "title" not in config, pid  # ignored by both viewers
        titles.append(config["foxglovePanelTitle"])
    assert len(set(titles)) == len(titles)


@pytest.mark.parametrize("name", NAMES)
def test_plot_legends_beside_the_plots(name):
    plots = {pid: c for pid, c in _layout(name)["configById"].items()
             if pid.startswith("Plot!")}
    assert len(plots) == 5
    for pid, config in plots.items():
        assert config["legendDisplay"] in ("left", "top"), pid
        assert config["legendDisplay"] != "floating"


def test_live_layout_plots_scroll_and_the_panels_are_the_same():
    recorded, live = (_layout(n) for n in NAMES)
    assert recorded["layout"] == live["layout"]
    for pid, config in live["configById"].items():
        if pid.startswith("Plot!"):
            assert config["followingViewWidth"] > 0
            assert "followingViewWidth" not in recorded["configById"][pid]


@pytest.mark.parametrize("name", NAMES)
def test_3d_camera_labels_and_pose_arrow(name):
    three = _layout(name)["configById"]["3D!walker"]
    camera = three["cameraState"]
    # nearly level (phi from +z) and beside the walker: the viewers orient the camera by
    # the walker's frame at the first frame (heading +y up the slope in the paper's
    # scenarios); thetaOffset 0 is the body's -y' side, world +x, across the slope
    assert camera["phi"] >= 70
    assert camera["thetaOffset"] == 0
    assert three["followTf"] == "walker" and three["followMode"] == "follow-position"
    # the world frame's label and axes hidden: nothing to overlap the walker's at t = 0
    assert three["transforms"]["frame:world"]["visible"] is False
    assert three["scene"]["transforms"]["labelSize"] < 0.2
    # the pose arrow reaches out of the body (0.6 m long, centred on the pose)
    pose = three["topics"]["/walker/pose"]
    assert pose["type"] == "arrow" and pose["arrowScale"][0] > 0.6


@pytest.fixture(scope="module")
def slope_recording(tmp_path_factory, paper_fmu_dir):
    path = tmp_path_factory.mktemp("layout") / "slope.mcap"
    run_scenario("paper-slope-16", fmu_dir=paper_fmu_dir, stop_time=2.0,
                 observers=[walk_assist_logger(path)])
    return path


@pytest.mark.parametrize("name", NAMES)
def test_message_paths_resolve_in_a_recording(name, slope_recording, monkeypatch):
    monkeypatch.setattr(mcap_checks, "LAYOUT", FOLDER / name)
    assert mcap_checks.check_layout_resolves(slope_recording) >= 20
