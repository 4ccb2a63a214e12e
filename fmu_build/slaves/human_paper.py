"""human_paper.fmu: the paper's open-loop user, F = f_m (1 + ripple sin(2 pi frequency t)).

No inputs; the output F at a communication point t is the force at t (no state). The
parameters are tunable: a value set between two steps (a timed event, e.g. the user stops
pushing: ``--at 3.0:human.f_m=0``) holds from the step that starts then.
"""

from __future__ import annotations

from ...models.human.paper import PaperUserParameters, paper_force
from .base import Check, SlaveBase, Variability, output, parameter

__all__ = ["HumanPaperSlave"]

_P = PaperUserParameters()


class HumanPaperSlave(SlaveBase):
    """The paper's user (section VI) as an FMU."""

    model_name = "human_paper"
    model_description = "The paper's user: F = f_m (1 + ripple sin(2 pi frequency t)) [N]"
    can_get_and_set_fmu_state = True

    variables = (
        parameter("f_m", _P.f_m, "N", "Mean push [N] (paper: 6, 10, 16)",
                  check=Check.NONNEGATIVE, variability=Variability.TUNABLE),
        parameter("ripple", _P.ripple, None, "Relative ripple amplitude [1] (paper: 0.2)",
                  check=Check.NONNEGATIVE, variability=Variability.TUNABLE),
        parameter("frequency", _P.frequency, "Hz", "Ripple frequency [Hz] (paper: 0.25)",
                  check=Check.NONNEGATIVE, variability=Variability.TUNABLE),
        output("F", "N", "Push along the walker's heading [N]"),
    )

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._params = _P
        self._time = 0.0

    def start(self, start_time: float) -> None:
        self._time = start_time

    def initialize(self) -> None:
        self._params = PaperUserParameters(self.f_m, self.ripple, self.frequency).validate()
        self._update()

    def step(self, current_time: float, step_size: float) -> None:
        p = self._params
        if (self.f_m, self.ripple, self.frequency) != (p.f_m, p.ripple, p.frequency):
            self._params = PaperUserParameters(self.f_m, self.ripple,
                                               self.frequency).validate()
        self._time = current_time + step_size
        self._update()

    def _update(self) -> None:
        p = self._params
        self.F = paper_force(self._time, p.f_m, p.ripple, p.frequency)

    def get_state(self) -> dict:
        return {"time": self._time}

    def set_state(self, state: dict) -> None:
        self._time = float(state["time"])
        self._update()
