"""human_speed.fmu: the closed-loop user of :mod:`walkassist.models.human.speed`.

Input ``v`` (the walker's heading speed), output ``F`` (a state: no direct feedthrough).
"""

from __future__ import annotations

from ...models.human import speed
from ...models.human.speed import SpeedUserParameters
from .base import Check, SlaveBase, input_, output, parameter

__all__ = ["HumanSpeedSlave"]

_P = SpeedUserParameters()


class HumanSpeedSlave(SlaveBase):
    """A user who pushes to keep a preferred speed (PI, 0 <= F <= F_max, muscle lag)."""

    model_name = "human_speed"
    model_description = ("Closed-loop user: PI on the speed error, push limited to "
                         "[0, F_max], first-order muscle lag T_m")
    can_get_and_set_fmu_state = True

    variables = (
        parameter("v_ref", _P.v_ref, "m/s", "Preferred walking speed [m/s]"),
        parameter("K_p", _P.K_p, "N.s/m", "Proportional gain [N s/m]",
                  check=Check.NONNEGATIVE),
        parameter("K_i", _P.K_i, "N/m", "Integral gain [N/m]", check=Check.NONNEGATIVE),
        parameter("T_m", _P.T_m, "s", "Muscle time constant [s]", check=Check.POSITIVE),
        parameter("F_max", _P.F_max, "N", "Strongest push [N]", check=Check.NONNEGATIVE),
        parameter("F_start", _P.F_start, "N", "Initial push [N], in [0, F_max]",
                  check=Check.NONNEGATIVE),
        input_("v", _P.v_ref, "m/s", "Walker heading speed [m/s]"),
        output("F", "N", "Push along the walker's heading [N], 0 <= F <= F_max"),
        output("q", "m", "Integral of the speed error v_ref - v [m]"),
    )

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._params = _P
        self._state = speed.initial_state(_P)

    def initialize(self) -> None:
        self._params = SpeedUserParameters(self.v_ref, self.K_p, self.K_i, self.T_m,
                                           self.F_max, self.F_start).validate()
        self._state = speed.initial_state(self._params)
        self.q, self.F = self._state

    def step(self, current_time: float, step_size: float) -> None:
        self._state = speed.integrate(self._state, step_size, self.v, self._params)
        self.q, self.F = self._state

    def get_state(self) -> dict:
        return {"state": list(self._state), "v": self.v}

    def set_state(self, state: dict) -> None:
        self._state = tuple(float(s) for s in state["state"])
        self.v = float(state["v"])
        self.q, self.F = self._state
