"""The goal of a walk: how far a final pose is from it, and what counts as reached.

One definition for the run summary (:mod:`walkassist.app.outcome`) and the offline
metrics (:mod:`walkassist.analysis.metrics`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["POSITION_TOLERANCE", "HEADING_TOLERANCE", "wrap_angle", "goal_errors",
           "within_tolerance"]

#: A walk has reached its goal when it ends this close to the goal position [m] ...
POSITION_TOLERANCE = 0.05
#: ... and heading [rad] (2 degrees).
HEADING_TOLERANCE = math.radians(2.0)


def wrap_angle(angle):
    """Angle wrapped to [-pi, pi) [rad] (float or array in, same shape out)."""
    return (np.asarray(angle, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


def goal_errors(x: float, y: float, theta: float, goal_x: float, goal_y: float,
                goal_theta: float) -> tuple[float, float]:
    """Position and heading error of a pose with respect to the goal.

    Parameters
    ----------
    x, y : float
        Position [m].
    theta : float
        Heading [rad].
    goal_x, goal_y : float
        Goal position [m].
    goal_theta : float
        Goal heading [rad].

    Returns
    -------
    (float, float)
        Distance to the goal position [m] and heading error theta - goal_theta wrapped
        to [-pi, pi) [rad].
    """
    return (float(math.hypot(x - goal_x, y - goal_y)),
            float(wrap_angle(theta - goal_theta)))


def within_tolerance(position_error: float, heading_error: float) -> bool:
    """True when both errors are within :data:`POSITION_TOLERANCE` and
    :data:`HEADING_TOLERANCE`."""
    return bool(position_error <= POSITION_TOLERANCE
                and abs(heading_error) <= HEADING_TOLERANCE)
