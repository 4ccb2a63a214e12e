"""The paper's user (section VI): an open-loop push F(t) = f_m (1 + ripple sin(2 pi f t)).

The paper prints ``f_m (1 + 0.2 sin(pi/2) t)``; the intended form is
F(t) = f_m (1 + 0.2 sin(pi t / 2)), i.e. ripple 0.2 at 0.25 Hz (see the paper notes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...errors import ParameterError

__all__ = ["PaperUserParameters", "paper_force"]


@dataclass(frozen=True)
class PaperUserParameters:
    """Parameters of the paper's user.

    Parameters
    ----------
    f_m : float
        Mean push [N] (paper: 6, 10 or 16); >= 0.
    ripple : float
        Relative amplitude of the gait ripple [1] (paper: 0.2); 0 <= ripple <= 1, so
        the user never pulls.
    frequency : float
        Ripple frequency [Hz] (paper: 0.25); >= 0.
    """

    f_m: float = 10.0
    ripple: float = 0.2
    frequency: float = 0.25

    def validate(self) -> "PaperUserParameters":
        """Raise :class:`~walkassist.errors.ParameterError` naming every bad value."""
        problems = []
        if not (math.isfinite(self.f_m) and self.f_m >= 0.0):
            problems.append(f"f_m = {self.f_m!r} must be finite and >= 0")
        if not (0.0 <= self.ripple <= 1.0):
            problems.append(f"ripple = {self.ripple!r} must be in [0, 1]")
        if not (math.isfinite(self.frequency) and self.frequency >= 0.0):
            problems.append(f"frequency = {self.frequency!r} must be finite and >= 0")
        if problems:
            raise ParameterError("bad user parameters", problems=problems,
                                 variable=problems[0].split(" ")[0])
        return self


def paper_force(t: float, f_m: float, ripple: float = 0.2, frequency: float = 0.25) -> float:
    """Push force of the paper's user at time ``t`` [s]: f_m (1 + ripple sin(2 pi f t)) [N]."""
    return f_m * (1.0 + ripple * math.sin(2.0 * math.pi * frequency * t))
