"""What a run means for a walk-assist robot: goal error and time in each controller mode.

The master's :class:`~walkassist.cosim.api.RunResult` knows no walker; the application
extends it into a :class:`WalkAssistResult`, from the run's final values and a
:class:`ModeTimer` observer of the controller's ``mode`` output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

from ..analysis.metrics import MODE_NAMES
from ..cosim.api import RunResult
from ..cosim.observer import ExecutionView, Observer, ns_to_s, reader
from ..models.goal import goal_errors, within_tolerance

__all__ = ["MODE_NAMES", "ModeTimer", "WalkAssistResult", "walk_assist_result"]


class ModeTimer(Observer):
    """Counts the simulated time spent in each controller mode.

    Parameters
    ----------
    component : str
        The controller's instance name (default ``"controller"``); a system without
        it, or whose FMU has no ``mode`` output, counts nothing.
    """

    def __init__(self, component: str = "controller") -> None:
        self.component = component
        self.counts: dict[int, int] = {}
        self._read = None

    def simulation_initialized(self, view: ExecutionView, time_ns: int) -> None:
        info = view.components.get(self.component)
        if info is not None and any(v.name == "mode" for v in info.variables):
            self._read = reader(view, self.component, ["mode"])

    def step_complete(self, view: ExecutionView, step_size_ns: int, time_ns: int) -> None:
        if self._read is not None:
            m = int(self._read()[0])
            self.counts[m] = self.counts.get(m, 0) + step_size_ns

    def checkpoint_state(self) -> dict:
        """The time counted in each mode so far (for a checkpoint)."""
        return dict(self.counts)

    def resumed(self, view: ExecutionView, checkpoint, state) -> None:
        """A resumed run counts on from the checkpoint's counts."""
        if state is not None:
            self.counts = dict(state)

    @property
    def mode_time(self) -> dict[str, float]:
        """Simulated time in each mode [s] by :data:`MODE_NAMES`; ``{}`` if no mode
        was observed."""
        if self._read is None:
            return {}
        out = {name: ns_to_s(self.counts.get(code, 0)) for code, name in MODE_NAMES.items()}
        for code, t in sorted(self.counts.items()):
            if code not in MODE_NAMES:
                out[f"mode_{code}"] = ns_to_s(t)
        return out


@dataclass(frozen=True)
class WalkAssistResult(RunResult):
    """A :class:`~walkassist.cosim.api.RunResult` with the walk-assist outcome.

    Attributes
    ----------
    goal_error_position : float or None
        Distance of the walker (x, y) from the controller's goal (goal_x, goal_y) [m];
        None without those components.
    goal_error_heading : float or None
        Heading error theta - goal_theta wrapped to [-pi, pi) [rad].
    mode_time : Mapping[str, float]
        Simulated time in each controller mode [s] (:data:`MODE_NAMES`); ``{}``
        without a controller.
    """

    goal_error_position: float | None = None
    goal_error_heading: float | None = None
    mode_time: Mapping[str, float] = field(default_factory=dict)

    @property
    def reached_goal(self) -> bool | None:
        """Within :data:`~walkassist.models.goal.POSITION_TOLERANCE` and
        :data:`~walkassist.models.goal.HEADING_TOLERANCE` of the goal at the end
        (None without a goal)."""
        if self.goal_error_position is None or self.goal_error_heading is None:
            return None
        return within_tolerance(self.goal_error_position, self.goal_error_heading)

    def summary(self) -> dict[str, Any]:
        """The master's summary plus goal errors, ``reached_goal`` and ``mode_time``."""
        out = super().summary()
        out.update({
            "goal_error_position": self.goal_error_position,
            "goal_error_heading": self.goal_error_heading,
            "goal_error_heading_deg": None if self.goal_error_heading is None
            else math.degrees(self.goal_error_heading),
            "reached_goal": self.reached_goal,
            "mode_time": dict(self.mode_time),
        })
        return out


def walk_assist_result(run: RunResult, timer: ModeTimer | None = None, *,
                       walker: str = "walker", controller: str = "controller"
                       ) -> WalkAssistResult:
    """The walk-assist outcome of ``run``.

    Parameters
    ----------
    run : RunResult
    timer : ModeTimer, optional
        The observer that counted the modes during ``run``.
    walker, controller : str
        Instance names of the walker and the controller.
    """
    f = run.final
    keys = [f"{walker}.{n}" for n in ("x", "y", "theta")] + \
           [f"{controller}.{n}" for n in ("goal_x", "goal_y", "goal_theta")]
    pos = head = None
    if all(k in f for k in keys):
        pos, head = goal_errors(*(float(f[k]) for k in keys))
    base = {fl.name: getattr(run, fl.name) for fl in fields(RunResult)}
    return WalkAssistResult(**base, goal_error_position=pos, goal_error_heading=head,
                            mode_time={} if timer is None else timer.mode_time)
