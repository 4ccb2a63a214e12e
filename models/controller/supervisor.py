"""The safety supervisor: the controller's last word on the gains (ISO 13482 style).

This module's first content is the vocabulary of its states; the supervisor itself
follows. The controller FMU outputs the state as the Integer ``safety``.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["SafetyState"]


class SafetyState(IntEnum):
    """State of the safety supervisor, the controller's ``safety`` output (Integer).

    OK
        a present user walks with the walker; the planner's gains pass (guarded).
    USER_ABSENT
        nobody holds the walker (let go): braking only, brought and held at rest.
    STOPPING
        a present user stopped pushing or pulls back, or a sensor is implausible:
        braking only, to rest at the comfortable deceleration.
    LIMIT_EXCEEDED
        the speed is above ``v_max`` (physics wins: the brakes cannot hold it).
    BRAKES_SATURATED
        more braking is needed than the brakes give (``tau_max``).
    EMERGENCY_STOP
        braking harder than the comfortable maximum deceleration, logged.
    """

    OK = 0
    USER_ABSENT = 1
    STOPPING = 2
    LIMIT_EXCEEDED = 3
    BRAKES_SATURATED = 4
    EMERGENCY_STOP = 5
