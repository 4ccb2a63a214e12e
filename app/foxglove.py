"""Builders of Foxglove's well-known messages (JSON encoding) for a walkassist run.

Every builder returns a plain ``dict`` with every field the published JSON Schema
requires (``@foxglove/schemas``, vendored in :mod:`._foxglove_schemas`), ready for
``json.dumps``. Times are integer nanoseconds of simulation time; lengths in metres,
angles in radians.

The walker frame ``walker`` is the body frame x'y'z' of the paper (Fig. 2): it sits at
the centre of mass, x' along the heading, z' normal to the slope. Its orientation in
``world`` is the rotation matrix of eq. 2, R = Rx(alpha) Rz(theta): a turn by the
heading theta about z, then a tilt by the slope angle alpha about the world x axis.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..recording.format import LOG_SCHEMA, LOG_SCHEMA_NAME, log_message, timestamp
from ._foxglove_schemas import SCHEMAS as _VENDORED

__all__ = [
    "SCHEMAS",
    "WORLD_FRAME",
    "WALKER_FRAME",
    "rotation_matrix",
    "rotation_quaternion",
    "timestamp",
    "frame_transform",
    "pose",
    "pose_in_frame",
    "poses_in_frame",
    "scene_entity",
    "scene_update",
    "walker_body_entity",
    "terrain_entity",
    "goal_entity",
    "force_arrow_entity",
    "log",
]

#: schema name (e.g. ``"foxglove.PoseInFrame"``) -> Foxglove's JSON Schema (JSON text) of
#: every well-known message walkassist writes.
SCHEMAS = {**_VENDORED, LOG_SCHEMA_NAME: LOG_SCHEMA}
#: ``foxglove.Log`` (:func:`walkassist.recording.format.log_message`).
log = log_message

WORLD_FRAME = "world"
WALKER_FRAME = "walker"

_ZERO_DURATION = {"sec": 0, "nsec": 0}


def rotation_matrix(theta: float, alpha: float) -> np.ndarray:
    """The rotation of eq. 2 from body axes x'y'z' to world axes.

    Parameters
    ----------
    theta : float
        Heading [rad], from the world x axis.
    alpha : float
        Slope angle [rad] at the walker's position, a rotation about the world x axis.

    Returns
    -------
    ndarray, shape (3, 3)
        R; its first column is the heading direction x' of eq. 3.
    """
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st, 0.0],
                     [ca * st, ca * ct, -sa],
                     [sa * st, sa * ct, ca]])


def rotation_quaternion(theta: float, alpha: float) -> dict:
    """The rotation of eq. 2 as a unit quaternion ``{"x", "y", "z", "w"}``.

    It is qx(alpha) * qz(theta), the product of the half-angle quaternions of the tilt
    about x and the turn about z, with ``w >= 0`` for |theta|, |alpha| < pi.
    """
    qx, qy, qz, qw = _quaternion(theta, alpha)
    return {"x": qx, "y": qy, "z": qz, "w": qw}


def _quaternion(theta: float, alpha: float) -> tuple[float, float, float, float]:
    ch, sh = math.cos(0.5 * theta), math.sin(0.5 * theta)
    ca, sa = math.cos(0.5 * alpha), math.sin(0.5 * alpha)
    return sa * ch, -sa * sh, ca * sh, ca * ch


def _vec(x: float, y: float, z: float) -> dict:
    return {"x": x, "y": y, "z": z}


def _rounded(values: Sequence[float], digits: int | None) -> Sequence[float]:
    """``values`` to ``digits`` significant digits (None: unchanged); zeros stay."""
    if digits is None:
        return values
    fmt = f"%.{digits}g"
    return [float(fmt % v) if v else v for v in values]


def _pose_fields(x: float, y: float, z: float, theta: float, alpha: float,
                 digits: int | None) -> tuple[dict, dict]:
    """The position and orientation dicts of a pose (see :func:`pose`)."""
    x, y, z, qx, qy, qz, qw = _rounded((x, y, z, *_quaternion(theta, alpha)), digits)
    return {"x": x, "y": y, "z": z}, {"x": qx, "y": qy, "z": qz, "w": qw}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def frame_transform(time_ns: int, x: float, y: float, z: float, theta: float,
                    alpha: float, *, parent: str = WORLD_FRAME,
                    child: str = WALKER_FRAME, digits: int | None = None) -> dict:
    """``foxglove.FrameTransform`` from ``parent`` (world) to ``child`` (the walker).

    Parameters
    ----------
    time_ns : int
        Simulation time [ns].
    x, y, z : float
        Position of the walker's centre of mass in the world [m].
    theta, alpha : float
        Heading and slope angle [rad]; the rotation is that of eq. 2.
    digits : int, optional
        Round the translation and rotation to this many significant digits.
    """
    translation, rotation = _pose_fields(x, y, z, theta, alpha, digits)
    return {"timestamp": timestamp(time_ns), "parent_frame_id": parent,
            "child_frame_id": child, "translation": translation, "rotation": rotation}


def pose(x: float, y: float, z: float, theta: float, alpha: float, *,
         digits: int | None = None) -> dict:
    """``foxglove.Pose`` at (x, y, z) [m] with the orientation of eq. 2, optionally
    rounded to ``digits`` significant digits."""
    position, orientation = _pose_fields(x, y, z, theta, alpha, digits)
    return {"position": position, "orientation": orientation}


def pose_in_frame(time_ns: int, x: float, y: float, z: float, theta: float,
                  alpha: float, *, frame_id: str = WORLD_FRAME,
                  digits: int | None = None) -> dict:
    """``foxglove.PoseInFrame`` of the walker in ``frame_id`` (arguments as :func:`pose`)."""
    return {"timestamp": timestamp(time_ns), "frame_id": frame_id,
            "pose": pose(x, y, z, theta, alpha, digits=digits)}


def poses_in_frame(time_ns: int, xs: Sequence[float], ys: Sequence[float],
                   thetas: Sequence[float], *, slope=None,
                   frame_id: str = WORLD_FRAME, digits: int | None = None) -> dict:
    """``foxglove.PosesInFrame`` of a planned path.

    Parameters
    ----------
    time_ns : int
        Simulation time the plan was made [ns].
    xs, ys, thetas : sequence of float, each of length n
        Planned positions [m] and headings [rad].
    slope : walkassist.models.slope.Slope, optional
        The ground: gives each pose its height z(y) and slope angle; flat if omitted.
    digits : int, optional
        Round positions and orientations to this many significant digits.
    """
    poses = []
    for x, y, th in zip(xs, ys, thetas):
        if slope is None:
            z, alpha = 0.0, 0.0
        else:
            z, dz = slope.derivatives(float(y))[:2]
            alpha = math.atan(dz)
        poses.append(pose(float(x), float(y), float(z), float(th), float(alpha),
                          digits=digits))
    return {"timestamp": timestamp(time_ns), "frame_id": frame_id, "poses": poses}


def scene_entity(time_ns: int, entity_id: str, *, frame_id: str = WORLD_FRAME,
                 arrows=(), cubes=(), spheres=(), cylinders=(), lines=(),
                 triangles=(), texts=(), frame_locked: bool = False,
                 metadata: dict | None = None) -> dict:
    """``foxglove.SceneEntity`` that stays until replaced (lifetime zero).

    The primitives are lists of the dicts of the corresponding Foxglove primitives.
    """
    return {"timestamp": timestamp(time_ns), "frame_id": frame_id, "id": entity_id,
            "lifetime": dict(_ZERO_DURATION), "frame_locked": frame_locked,
            "metadata": [{"key": k, "value": str(v)} for k, v in (metadata or {}).items()],
            "arrows": list(arrows), "cubes": list(cubes), "spheres": list(spheres),
            "cylinders": list(cylinders), "lines": list(lines),
            "triangles": list(triangles), "texts": list(texts), "models": []}


def scene_update(entities: Sequence[dict] = (), deletions: Sequence[dict] = ()) -> dict:
    """``foxglove.SceneUpdate`` of ``entities`` (see :func:`scene_entity`)."""
    return {"deletions": list(deletions), "entities": list(entities)}


def walker_body_entity(time_ns: int, *, r: float = 0.075, b: float = 0.4,
                       length: float = 0.6, height: float = 0.9) -> dict:
    """The walker's body in its own frame: a frame, two wheels and the handle bar.

    Parameters
    ----------
    r : float
        Wheel radius [m].
    b : float
        Half the distance between the wheels [m].
    length, height : float
        Size of the frame along the heading and of the handles above ground [m].
    """
    frame_color = _color(0.25, 0.45, 0.85, 0.8)
    wheel_color = _color(0.1, 0.1, 0.1, 1.0)
    # The frame origin is the walker's ground point (x, y, z(y)); the wheel axle is
    # r above it, along z' (normal to the slope).
    base = {"pose": {"position": _vec(0.0, 0.0, r), "orientation": dict(_IDENTITY)},
            "size": _vec(length, 2.0 * b, 0.04), "color": frame_color}
    handles = {"pose": {"position": _vec(-0.5 * length, 0.0, 0.5 * (height + r)),
                        "orientation": dict(_IDENTITY)},
               "size": _vec(0.04, 2.0 * b, height - r), "color": frame_color}
    # Cylinders extend along their local z: turn them by 90 degrees about x.
    axle = {"x": math.sqrt(0.5), "y": 0.0, "z": 0.0, "w": math.sqrt(0.5)}
    wheels = [{"pose": {"position": _vec(0.0, side * b, r), "orientation": dict(axle)},
               "size": _vec(2.0 * r, 2.0 * r, 0.03), "bottom_scale": 1.0,
               "top_scale": 1.0, "color": wheel_color} for side in (-1.0, 1.0)]
    return scene_entity(time_ns, "walker/body", frame_id=WALKER_FRAME,
                        cubes=[base, handles], cylinders=wheels, frame_locked=True)


def terrain_entity(time_ns: int, slope, *, x_range: tuple[float, float],
                   y_range: tuple[float, float], n: int = 60,
                   line_spacing: float = 1.0) -> dict:
    """The ground surface z(y) over a rectangle of the world, drawn so that its relief
    shows in a 3D view.

    A surface of one flat colour shows no relief (the viewers do not shade triangles by
    their slope), so the surface is tinted by height (green at its lowest, sand at its
    highest; green all over on flat ground), carries a mesh of lines every
    ``line_spacing`` across and up the slope (following z(y), 5 mm above the surface;
    also a scale), and has a thick border whose edges up the slope draw the profile.
    Coordinates are rounded to 0.1 mm.

    Parameters
    ----------
    slope : walkassist.models.slope.Slope or None
        The ground profile; ``None`` is flat ground.
    x_range, y_range : tuple of float
        Extent of the drawn surface [m].
    n : int, default 60
        Number of samples along y.
    line_spacing : float, default 1.0
        Distance between the lines of the mesh [m].
    """
    x0, x1 = float(x_range[0]), float(x_range[1])
    ys = np.linspace(float(y_range[0]), float(y_range[1]), max(int(n), 2))
    zs = _heights(slope, ys)
    span = float(zs.max() - zs.min())
    low, high = np.array([0.55, 0.7, 0.45]), np.array([0.85, 0.72, 0.45])
    points, colors = [], []
    for y, z in zip(ys.tolist(), zs.tolist()):
        share = 0.0 if span < 1e-6 else (z - float(zs.min())) / span
        color = _color(*(low + share * (high - low)).tolist(), 0.75)
        points += [_point(x0, y, z), _point(x1, y, z)]
        colors += [color, dict(color)]
    indices = []
    for i in range(len(ys) - 1):
        a, b, c, d = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
        indices += [a, b, c, b, d, c]
    surface = {"pose": _origin(), "points": points, "color": _color(*low.tolist(), 0.75),
               "colors": colors, "indices": indices}
    lift = zs + 0.005
    return scene_entity(time_ns, "terrain", triangles=[surface],
                        lines=[_terrain_mesh(slope, x0, x1, ys, lift, line_spacing),
                               _terrain_outline(x0, x1, ys, lift)])


def _heights(slope, ys: np.ndarray) -> np.ndarray:
    """z(y) [m] at ``ys``; zeros for flat ground (``slope`` None)."""
    if slope is None:
        return np.zeros_like(ys)
    return np.broadcast_to(np.asarray(slope.height(ys), dtype=float), ys.shape).copy()


def _point(x: float, y: float, z: float) -> dict:
    return _vec(round(x, 4), round(y, 4), round(z, 4))


def _origin() -> dict:
    return {"position": _vec(0.0, 0.0, 0.0), "orientation": dict(_IDENTITY)}


def _line(kind: int, points: list, thickness_px: float, color: dict,
          indices: Sequence[int] = ()) -> dict:
    """``foxglove.LinePrimitive`` in the entity's frame, ``thickness_px`` wide on screen."""
    return {"type": kind, "pose": _origin(), "thickness": float(thickness_px),
            "scale_invariant": True, "points": points, "color": color, "colors": [],
            "indices": list(indices)}


_LINE_LOOP, _LINE_LIST = 1, 2


def _terrain_mesh(slope, x0: float, x1: float, ys: np.ndarray, zs: np.ndarray,
                  spacing: float) -> dict:
    """A line list: lines across the slope (along x) at every ``spacing`` of y, and
    lines up the slope through the samples ``(ys, zs)`` at every ``spacing`` of x."""
    spacing = max(float(spacing), 1e-3)
    across = np.arange(float(ys[0]), float(ys[-1]) + 1e-9, spacing)
    points = []
    for y, z in zip(across.tolist(), (_heights(slope, across) + 0.005).tolist()):
        points += [_point(x0, y, z), _point(x1, y, z)]
    indices = list(range(len(points)))
    for x in np.arange(x0, x1 + 1e-9, spacing).tolist():
        first = len(points)
        points += [_point(x, y, z) for y, z in zip(ys.tolist(), zs.tolist())]
        for i in range(first, len(points) - 1):
            indices += [i, i + 1]
    return _line(_LINE_LIST, points, 1.0, _color(0.3, 0.45, 0.25, 0.8), indices)


def _terrain_outline(x0: float, x1: float, ys: np.ndarray, zs: np.ndarray) -> dict:
    """A loop round the surface, drawn thick: its two edges up the slope show the
    profile z(y) from the side."""
    points = ([_point(x1, y, z) for y, z in zip(ys.tolist(), zs.tolist())]
              + [_point(x0, y, z) for y, z in zip(ys[::-1].tolist(), zs[::-1].tolist())])
    return _line(_LINE_LOOP, points, 3.0, _color(0.2, 0.35, 0.15, 1.0))


def goal_entity(time_ns: int, x: float, y: float, z: float, theta: float) -> dict:
    """The goal: a disc at (x, y, z) [m] and an arrow along the goal heading [rad]."""
    marker = {"pose": {"position": _vec(x, y, z), "orientation": dict(_IDENTITY)},
              "size": _vec(0.3, 0.3, 0.02), "bottom_scale": 1.0, "top_scale": 1.0,
              "color": _color(0.9, 0.2, 0.2, 0.7)}
    arrow = {"pose": pose(x, y, z + 0.02, theta, 0.0), "shaft_length": 0.4,
             "shaft_diameter": 0.03, "head_length": 0.12, "head_diameter": 0.08,
             "color": _color(0.9, 0.2, 0.2, 1.0)}
    return scene_entity(time_ns, "goal", cylinders=[marker], arrows=[arrow])


def force_arrow_entity(time_ns: int, force: float, *, scale: float = 0.05,
                       height: float = 0.8) -> dict:
    """The user's push ``force`` [N] as an arrow along the heading, in the walker frame.

    The shaft is ``scale`` [m/N] times |force| long and points backwards when the
    force is negative; it starts at the handles, ``height`` [m] above the ground point.
    """
    length = abs(float(force)) * scale
    backwards = force < 0.0
    orientation = {"x": 0.0, "y": 0.0, "z": 1.0, "w": 0.0} if backwards else dict(_IDENTITY)
    arrow = {"pose": {"position": _vec(-0.3, 0.0, height), "orientation": orientation},
             "shaft_length": length, "shaft_diameter": 0.03,
             "head_length": min(0.1, 0.5 * length), "head_diameter": 0.07,
             "color": _color(1.0, 0.6, 0.0, 1.0)}
    return scene_entity(time_ns, "walker/user_force", frame_id=WALKER_FRAME,
                        arrows=[arrow], frame_locked=True)
