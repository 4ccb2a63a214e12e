"""The walker's Foxglove visualisation, an extension of the master's MCAP logger.

:class:`WalkerVisualisation` (a :class:`~walkassist.cosim.observer.mcap_log.LoggerExtension`)
writes, for a system that has the components it draws (default names ``walker``,
``human``, ``controller``; each topic only when its variables exist):

- ``/tf`` (``foxglove.FrameTransform``, ``world`` -> ``walker``, the rotation of eq. 2)
  and ``/walker/pose`` (``foxglove.PoseInFrame``) from the walker's ``x, y, z, theta,
  alpha``, and ``/walker/user_force`` (``foxglove.SceneUpdate``, the push as an arrow)
  from the human's ``F`` (else the walker's), every ``viz_period_ns``;
- ``/controller/plan`` (``foxglove.PosesInFrame``) at the first of these ticks after
  a re-plan (``replan_count`` changed, or the preview when there is no
  ``replan_count``) from ``plan_x_<i>``, ``plan_y_<i>``, ``plan_theta_<i>``;
- ``/scene`` (``foxglove.SceneUpdate``: terrain, goal and walker body, once);
- controller mode changes and fallbacks as lines of ``/log``.

:func:`walk_assist_logger` is the logger the application uses: the master's
:class:`~walkassist.cosim.observer.mcap_log.McapObserver` with this extension, the controller's
wall-clock variable (:data:`WALL_CLOCK_VARIABLES`) and the plan preview's digits
(:data:`DIGITS_OVERRIDES`).
"""

from __future__ import annotations

import math
import os
from typing import Any, Mapping, Sequence

from ..cosim.observer import EventLevel, ExecutionView, reader
from ..cosim.observer.mcap_log import LoggerExtension, McapObserver, Publisher, WallClock
from ..models import slope as slope_models
from ..models.controller.mpc import ControllerMode
from ..recording import format as fmt
from ..recording.sink import MessageSink
from . import foxglove
from .outcome import MODE_NAMES

__all__ = [
    "WalkerVisualisation",
    "walk_assist_logger",
    "WALL_CLOCK_VARIABLES",
    "DIGITS_OVERRIDES",
    "VIZ_DIGITS",
    "TOPICS",
]

#: The controller's variables that measure the host's wall clock (its solver time).
WALL_CLOCK_VARIABLES = ("controller.solve_time",)
#: The controller's plan preview points, a picture of the plan: 6 significant digits.
DIGITS_OVERRIDES = {"controller.plan_[xyt]*_[0-9]*": 6}
#: Significant digits of the floats of the Foxglove messages (pose, plan, arrows): 1 um
#: over 10 m, far below what a 3D view shows.
VIZ_DIGITS = 7
#: Topic -> schema name of every channel the visualisation may declare.
TOPICS = {"/tf": "foxglove.FrameTransform", "/walker/pose": "foxglove.PoseInFrame",
          "/walker/user_force": "foxglove.SceneUpdate",
          "/controller/plan": "foxglove.PosesInFrame", "/scene": "foxglove.SceneUpdate"}


def _channel(topic: str) -> fmt.Channel:
    name = TOPICS[topic]
    return fmt.Channel(topic, name, foxglove.SCHEMAS[name].encode())


class WalkerVisualisation(LoggerExtension):
    """The walker's Foxglove topics (see the module docstring).

    Parameters
    ----------
    viz_period_ns : int, default 200_000_000
        Period [ns] of ``/tf``, ``/walker/pose``, ``/walker/user_force`` (and of the
        check for a new plan); they are written at the first step at or after each
        multiple, i.e. every step when the step is longer. Foxglove's 3D panel
        interpolates between transforms, so the walker moves smoothly at 5 Hz; the
        component channels get every step regardless.
    walker, human, controller : str
        The instance names of the components drawn.
    digits : int or None, default :data:`VIZ_DIGITS`
        Significant digits of the messages' floats (None: exact).
    """

    def __init__(self, *, viz_period_ns: int = 200_000_000, walker: str = "walker",
                 human: str = "human", controller: str = "controller",
                 digits: int | None = VIZ_DIGITS) -> None:
        if viz_period_ns <= 0:
            raise ValueError("viz_period_ns must be > 0")
        self.viz_period_ns = int(viz_period_ns)
        self.names = (walker, human, controller)
        self.digits = digits
        self._reset()

    def _reset(self) -> None:
        self._next_viz_ns = 0
        self._mode = self._mode_raw = self._fallbacks = self._plan = None
        self._read_pose = self._read_force = self._read_mode = None
        self._read_plan = self._read_replan = None
        self._slope = None
        self._scene = False

    # -- the extension's hooks -------------------------------------------------

    def channels(self, view: ExecutionView) -> Sequence[fmt.Channel]:
        """The topics whose variables the system has."""
        self._reset()
        walker, human, controller = self.names

        def find(component, *names):
            comp = view.components.get(component)
            if comp is None or not set(names) <= {v.name for v in comp.variables}:
                return None
            return reader(view, component, names)

        self._read_pose = find(walker, "x", "y", "z", "theta", "alpha")
        self._read_force = find(human, "F") or find(walker, "F")
        # mode and fallback_count (a constant 0 stands in for a missing fallback_count)
        self._read_mode = find(controller, "mode", "fallback_count")
        read_mode = find(controller, "mode")
        if self._read_mode is None and read_mode is not None:
            self._read_mode = lambda: (*read_mode(), 0)
        ctrl = view.components.get(controller)
        if ctrl is not None:
            names = {v.name for v in ctrl.variables}
            n = 0
            while f"plan_x_{n}" in names and f"plan_y_{n}" in names:
                n += 1
            cols = [f"plan_{q}_{i}" for q in ("x", "y", "theta") for i in range(n)]
            if n and all(c in names for c in cols):
                self._read_plan = find(controller, *cols)
                self._read_replan = find(controller, "replan_count")
        self._slope = slope_from_parameters(view.parameters, walker)
        topics = []
        if self._read_pose is not None:
            topics += ["/tf", "/walker/pose"]
        if self._read_force is not None:
            topics.append("/walker/user_force")
        if self._read_plan is not None:
            topics.append("/controller/plan")
        if walker in view.components:
            topics.append("/scene")
            self._scene = True
        return [_channel(t) for t in topics]

    def initialized(self, view: ExecutionView, time_ns: int, out: Publisher) -> None:
        """Write the scene (terrain, goal, walker body)."""
        self._next_viz_ns = time_ns
        if self._scene:
            out.publish("/scene", time_ns, self._scene_update(view, time_ns))

    def checkpoint_state(self) -> tuple:
        """The next tick and the mode and plan last seen (for a checkpoint)."""
        return (self._next_viz_ns, self._mode, self._mode_raw, self._fallbacks, self._plan)

    def restore(self, view: ExecutionView, state) -> None:
        """A resumed run: take up :meth:`checkpoint_state`'s state (the scene is in the
        recording already)."""
        if state is not None:
            (self._next_viz_ns, self._mode, self._mode_raw, self._fallbacks,
             self._plan) = state

    def sampled(self, view: ExecutionView, time_ns: int, out: Publisher) -> None:
        """Log mode changes; every ``viz_period_ns`` the pose, push and a new plan."""
        if self._read_mode is not None:
            self._check_mode(time_ns, out)
        if time_ns >= self._next_viz_ns:
            self._next_viz_ns = time_ns + self.viz_period_ns
            self._write_viz(time_ns, out)
            if self._read_plan is not None:
                self._check_plan(time_ns, out)

    # -- the messages -----------------------------------------------------------

    def _write_viz(self, time_ns: int, out: Publisher) -> None:
        ts = max(time_ns, 0)
        digits = self.digits
        if self._read_pose is not None:
            x, y, z, theta, alpha = (float(v) for v in self._read_pose())
            if all(map(math.isfinite, (x, y, z, theta, alpha))):
                out.publish("/tf", time_ns, foxglove.frame_transform(
                    ts, x, y, z, theta, alpha, digits=digits))
                out.publish("/walker/pose", time_ns, foxglove.pose_in_frame(
                    ts, x, y, z, theta, alpha, digits=digits))
        if self._read_force is not None:
            force = float(self._read_force()[0])
            if math.isfinite(force):
                if digits is not None:
                    force = float(f"{force:.{digits}g}")
                out.publish("/walker/user_force", time_ns, foxglove.scene_update(
                    [foxglove.force_arrow_entity(ts, force)]))

    def _check_mode(self, time_ns: int, out: Publisher) -> None:
        raw = self._read_mode()
        if raw == self._mode_raw:
            return
        self._mode_raw = raw
        mode, fallbacks = (int(v) for v in raw)
        source = self.names[2]
        if mode != self._mode:
            if self._mode is not None or mode != 0:
                before = ("start" if self._mode is None
                          else MODE_NAMES.get(self._mode, str(self._mode)))
                level = (EventLevel.WARNING if mode == ControllerMode.FALLBACK
                         else EventLevel.INFO)
                out.log(time_ns, level, source,
                        f"mode {before} -> {MODE_NAMES.get(mode, str(mode))}")
            self._mode = mode
        if self._fallbacks is not None and fallbacks > self._fallbacks:
            out.log(time_ns, EventLevel.WARNING, source,
                    f"fallback: planner failed, fallback_count = {fallbacks}")
        self._fallbacks = fallbacks

    def _check_plan(self, time_ns: int, out: Publisher) -> None:
        # a new plan when replan_count moves, else whenever the preview changes
        marker = (self._read_replan or self._read_plan)()
        if marker == self._plan:
            return
        self._plan = marker
        plan = self._read_plan()
        n = len(plan) // 3
        if not all(map(math.isfinite, plan)):
            return
        out.publish("/controller/plan", time_ns, foxglove.poses_in_frame(
            max(time_ns, 0), plan[:n], plan[n:2 * n], plan[2 * n:], slope=self._slope,
            digits=self.digits))

    def _scene_update(self, view: ExecutionView, time_ns: int) -> dict:
        p = view.parameters
        walker, _, controller = self.names
        ts = max(time_ns, 0)

        def par(name, default):
            try:
                return float(p.get(name, default))
            except (TypeError, ValueError):
                return default

        entities = [foxglove.walker_body_entity(ts, r=par(f"{walker}.r", 0.075),
                                                b=par(f"{walker}.b", 0.4))]
        xs = [par(f"{walker}.x_start", 0.0)]
        ys = [par(f"{walker}.y_start", 0.0)]
        if f"{controller}.goal_x" in p or f"{controller}.goal_y" in p:
            gx, gy = par(f"{controller}.goal_x", 0.0), par(f"{controller}.goal_y", 0.0)
            gz = 0.0 if self._slope is None else float(self._slope.height(gy))
            entities.append(foxglove.goal_entity(
                ts, gx, gy, gz, par(f"{controller}.goal_theta", math.pi / 2)))
            xs.append(gx)
            ys.append(gy)
        margin = 2.0
        entities.append(foxglove.terrain_entity(
            ts, self._slope, x_range=(min(xs) - margin, max(xs) + margin),
            y_range=(min(ys) - margin, max(ys) + margin)))
        return foxglove.scene_update(entities)


def slope_from_parameters(parameters: Mapping[str, Any], walker: str = "walker"):
    """The walker's ground profile from its parameters (``slope_type`` 1: logistic,
    2: piecewise cubic table), or None (flat, or not understood)."""
    kind = parameters.get(f"{walker}.slope_type", 0)
    try:
        kind = int(kind)
        if kind == 1:
            return slope_models.LogisticSlope(
                h=float(parameters.get(f"{walker}.slope_h", 0.2)),
                k=float(parameters.get(f"{walker}.slope_k", 2.0)),
                y0=float(parameters.get(f"{walker}.slope_y0", 3.0)))
        if kind == 2:
            return slope_models.PiecewiseCubicSlope.from_text(
                str(parameters.get(f"{walker}.slope_table", "")))
    except (TypeError, ValueError, ArithmeticError):
        return None
    return None


def walk_assist_logger(path: str | os.PathLike | None, *,
                       command_line: Sequence[str] | None = None,
                       wall_clock: WallClock = WallClock.RECORD,
                       significant_digits: int | None = fmt.SIGNIFICANT_DIGITS,
                       zstd_level: int = 1, chunk_period_ns: int = 1_000_000_000,
                       viz_period_ns: int = 200_000_000,
                       sinks: Sequence[MessageSink] = ()) -> McapObserver:
    """The application's MCAP logger: every component channel, ``/log``, the metadata,
    and the walker's Foxglove topics (:class:`WalkerVisualisation`).

    The keywords are those of :class:`~walkassist.cosim.observer.mcap_log.McapObserver` and of
    :class:`WalkerVisualisation`; the wall-clock variables are
    :data:`WALL_CLOCK_VARIABLES`, the digits overrides :data:`DIGITS_OVERRIDES`.
    """
    return McapObserver(path, command_line=command_line, chunk_period_ns=chunk_period_ns,
                        wall_clock=wall_clock, wall_clock_variables=WALL_CLOCK_VARIABLES,
                        significant_digits=significant_digits,
                        digits_overrides=DIGITS_OVERRIDES, zstd_level=zstd_level,
                        extensions=(WalkerVisualisation(viz_period_ns=viz_period_ns),),
                        sinks=sinks)
