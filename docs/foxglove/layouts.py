"""Writes the two Foxglove/Lichtblick layouts of this folder from one description.

    python docs/foxglove/layouts.py        # rewrites walkassist-layout.json and
                                           # walkassist-live-layout.json

- ``walkassist-layout.json``: for a recording (``walkassist run`` -> ``.mcap``);
- ``walkassist-live-layout.json``: the same panels for a live connection
  (``walkassist run --live``, ``walkassist serve``); its plots scroll, showing the last
  :data:`LIVE_WINDOW_S` seconds, since a live source has no end to fit the x axis to.

Both viewers read a panel's title from its config: Foxglove from
``foxglovePanelTitle``, Lichtblick from ``lichtblickPanelTitle``; every panel has both.
Legends sit in a sidebar left of each plot (``legendDisplay: "left"``), labels without
values (at 12 significant digits the values squeezed the labels to "v [..."), so that
they never cover the curves.

The 3D panel follows the walker's position (``follow-position``); the viewers take the
camera's orientation from the walker's frame at the panel's first frame (Foxglove
Studio's "unfollow pose snapshot", kept by Lichtblick), i.e. from the walker's heading
at the start of a recording or when a live viewer connects. ``thetaOffset`` 0 puts the
camera on the walker's right (-y' of the body frame), nearly level: for the paper's
scenarios, which start heading +y up the slope, the camera looks across the slope
from +x and the 0.2 m hill of ``paper-slope-16`` rises to the right. The terrain is
tinted by height and carries a 1 m mesh and a border along the profile
(:func:`walkassist.app.foxglove.terrain_entity`), since one flat colour shows no
relief. The world frame's axes and label are hidden (the grid shows the world), so the
walker's small label does not overlap another at t = 0; the pose arrow is longer than
the body and coloured apart from it.

Checked in a viewer by ``make viewer-check`` (``tools/viewer_check/``: Foxglove Studio
1.48 in headless Chromium, screenshots in ``build/viewer/shots/``).
"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Width of the scrolling x axis of the live layout's plots [s].
LIVE_WINDOW_S = 10.0
#: Width of the legend sidebar of the plots [px].
LEGEND_WIDTH_PX = 170

_TITLE_KEYS = ("foxglovePanelTitle", "lichtblickPanelTitle")


def _titled(title: str, config: dict) -> dict:
    return {**{key: title for key in _TITLE_KEYS}, **config}


def _plot(title: str, *series: tuple[str, str]) -> dict:
    return _titled(title, {
        "paths": [{"value": path, "enabled": True, "timestampMethod": "receiveTime",
                   "label": label} for path, label in series],
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "left",
        "showPlotValuesInLegend": False,
        "sidebarDimension": LEGEND_WIDTH_PX,
        "isSynced": True,
        "xAxisVal": "timestamp",
    })


def _three_d() -> dict:
    return _titled("Walker, terrain, plan and user force", {
        # spherical around the followed frame: phi from +z, theta = -thetaOffset about
        # z; thetaOffset -90 puts the camera on the +x side, looking along -x, with +y
        # (the walking direction) to the right of the view
        "cameraState": {
            "perspective": True, "distance": 7.0, "phi": 84, "thetaOffset": 0,
            "targetOffset": [0, 0, 0], "target": [0, 0, 0],
            "targetOrientation": [0, 0, 0, 1], "fovy": 35, "near": 0.05, "far": 500,
        },
        "followMode": "follow-position",
        "followTf": "walker",
        "scene": {
            "enableStats": False,
            "backgroundColor": "#f4f4f4",
            "transforms": {"showLabel": True, "labelSize": 0.08, "axisScale": 0.3,
                           "lineWidth": 1},
        },
        "transforms": {"frame:world": {"visible": False},
                       "frame:walker": {"visible": True}},
        "topics": {
            "/scene": {"visible": True},
            "/walker/user_force": {"visible": True},
            "/controller/plan": {"visible": True, "type": "line", "lineWidth": 0.04,
                                 "gradient": ["#2b6cb0ff", "#63b3edff"]},
            "/walker/pose": {"visible": True, "type": "arrow",
                             "arrowScale": [1.0, 0.07, 0.07], "color": "#d53f8cff"},
        },
        "layers": {
            "grid": {"visible": True, "frameLocked": True, "label": "Grid",
                     "instanceId": "grid", "layerId": "foxglove.Grid", "frameId": "world",
                     "size": 20, "divisions": 40, "lineWidth": 1, "color": "#a0aec0",
                     "position": [0, 0, 0], "rotation": [0, 0, 0], "order": 1},
        },
        "publish": {"type": "point", "poseTopic": "/move_base_simple/goal",
                    "pointTopic": "/clicked_point", "poseEstimateTopic": "/initialpose",
                    "poseEstimateXDeviation": 0.5, "poseEstimateYDeviation": 0.5,
                    "poseEstimateThetaDeviation": 0.26179939},
        "imageMode": {},
    })


def layout(*, live: bool = False) -> dict:
    """The layout as a dict; ``live``: plots scroll over :data:`LIVE_WINDOW_S`."""
    plots = {
        "Plot!pose": _plot("Pose", ("/walker.x", "x [m]"), ("/walker.y", "y [m]"),
                           ("/walker.z", "z [m]"), ("/walker.theta", "theta [rad]"),
                           ("/walker.alpha", "alpha [rad]")),
        "Plot!speeds": _plot("Speeds", ("/walker.v", "v [m/s]"),
                             ("/walker.omega", "omega [rad/s]"),
                             ("/walker.wheel_speed_r", "right wheel [rad/s]"),
                             ("/walker.wheel_speed_l", "left wheel [rad/s]")),
        "Plot!forces": _plot("User force and gravity force",
                             ("/human.F", "user F [N]"), ("/walker.F_g", "gravity F_g [N]")),
        "Plot!gains": _plot("Braking gains", ("/controller.K_r", "K_r [N m s/rad]"),
                            ("/controller.K_l", "K_l [N m s/rad]")),
        "Plot!torques": _plot("Wheel torques", ("/walker.tau_r", "tau_r [N m]"),
                              ("/walker.tau_l", "tau_l [N m]")),
    }
    if live:
        for config in plots.values():
            config["followingViewWidth"] = LIVE_WINDOW_S
    configs = {
        "3D!walker": _three_d(),
        **plots,
        "StateTransitions!mode": _titled("Controller mode", {
            "paths": [{"value": "/controller.mode", "timestampMethod": "receiveTime",
                       "label": "mode: 0 passive, 1 free heading, 2 active, 3 fallback, "
                                "4 done"}],
            "isSynced": True, "showPoints": True}),
        "RosOut!log": _titled("Log", {"searchTerms": [], "minLogLevel": 1,
                                      "topicToRender": "/log"}),
    }
    return {
        "configById": configs,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "direction": "row", "splitPercentage": 50,
            "first": {"direction": "column", "splitPercentage": 70, "first": "3D!walker",
                      "second": {"direction": "column", "splitPercentage": 50,
                                 "first": "StateTransitions!mode", "second": "RosOut!log"}},
            # heights for the legends' rows (5, 4, 2, 2, 2): 25, 21, 18, 18, 18 %
            "second": {"direction": "column", "splitPercentage": 25, "first": "Plot!pose",
                       "second": {"direction": "column", "splitPercentage": 28,
                                  "first": "Plot!speeds",
                                  "second": {"direction": "column", "splitPercentage": 33,
                                             "first": "Plot!forces",
                                             "second": {"direction": "column",
                                                        "splitPercentage": 50,
                                                        "first": "Plot!gains",
                                                        "second": "Plot!torques"}}}},
        },
    }


#: file name -> layout
FILES = {"walkassist-layout.json": lambda: layout(),
         "walkassist-live-layout.json": lambda: layout(live=True)}


def text(name: str) -> str:
    """The JSON text of layout file ``name`` (as written)."""
    return json.dumps(FILES[name](), indent=2) + "\n"


def main() -> None:
    for name in FILES:
        (HERE / name).write_text(text(name))


if __name__ == "__main__":
    main()
