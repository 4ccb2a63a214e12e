"""The safety case of a recorded run (issue 22): what happens when nobody pushes.

Plain functions over a loaded run (:func:`~walkassist.recording.reader.load_run`), with
the conventions of :mod:`walkassist.analysis.metrics`: the walker's samples ``t_0 .. t_n``
cut the run into intervals ``[t_k, t_k+1)``; the walker's input ``F`` of an interval is
logged at its right end ``t_k+1``, outputs (the controller's ``safety``, the human's
``grip``) at its left end ``t_k``.

- *Nobody pushes* in an interval when the push the walker gets, ``walker.F``, is at most
  :data:`PUSH_THRESHOLD` (0.5 N): letting go, stopping, pulling back.
- A *let-go* starts at the first interval where nobody pushes, or where the human's
  ``grip`` output (when recorded) is false, after an interval with a push and a grip; it
  lasts until the next interval with a push and a grip, or the end of the run.
- The walker is *at rest* when its heading speed ``|walker.v|`` is below
  :data:`REST_SPEED` (0.05 m/s).
- The speed limit is the controller's ``v_max`` parameter.
- The safety states are the codes of the controller's ``safety`` output
  (:class:`~walkassist.models.controller.supervisor.SafetyState`); a recording of a
  controller without that output has NaN times in every state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..models.controller.supervisor import SafetyState
from ..recording.reader import Run
from .metrics import interval_energy, path_segments

__all__ = ["PUSH_THRESHOLD", "REST_SPEED", "CREEP_WINDOW", "SAFETY_STATE_NAMES", "SAFETY_METRIC_UNITS",
           "LetGo", "let_gos", "safety_metrics"]

#: A push of at most this much [N] is no push (``walker.F``).
PUSH_THRESHOLD = 0.5

#: Below this heading speed [m/s] the walker is at rest.
REST_SPEED = 0.05

#: The creep of a let-go is its largest speed over this last stretch [s] of the let-go,
#: once at rest.
CREEP_WINDOW = 1.0

#: Safety state codes and their names in metric keys (``user_absent``, ...).
SAFETY_STATE_NAMES: dict[int, str] = {int(s): s.name.lower() for s in SafetyState}

#: Unit of each key of :func:`safety_metrics` (keys absent here are counts or flags).
SAFETY_METRIC_UNITS: dict[str, str] = {
    "let_go_time_to_rest_max": "s", "let_go_distance_to_rest_max": "m",
    "let_go_distance_max": "m", "let_go_speed_rise_max": "m/s",
    "let_go_speed_after_rest_max": "m/s", "let_go_creep_speed_max": "m/s",
    "energy_injected_unpushed": "J",
    "v_max": "m/s", "speed_max": "m/s", "speed_over_limit_max": "m/s",
    "time_over_limit": "s", "deceleration_max": "m/s^2",
    **{f"time_in_safety_{name}": "s" for name in SAFETY_STATE_NAMES.values()},
}


@dataclass(frozen=True)
class LetGo:
    """One let-go and what the walker did until the next push.

    Attributes
    ----------
    time : float
        Start of the first interval without a push (or grip) [s].
    end : float
        Start of the next interval with a push and a grip, or the end of the run [s].
    speed : float
        ``|v|`` at ``time`` [m/s].
    time_to_rest : float
        From ``time`` to the first sample at rest [s]; inf if the walker is not at rest
        before ``end``.
    distance_to_rest : float
        Path length from ``time`` to that sample [m]; inf if not at rest.
    distance : float
        Path length from ``time`` to ``end`` [m].
    speed_rise : float
        Largest ``|v|`` between ``time`` and ``end`` above ``speed`` [m/s] (>= 0): the
        walker speeding up on its own.
    speed_after_rest : float
        Largest ``|v|`` from the first sample at rest to ``end`` [m/s]: below
        :data:`REST_SPEED` if the walker stayed at rest; NaN if not at rest.
    creep_speed : float
        Largest ``|v|`` over the last :data:`CREEP_WINDOW` before ``end`` that is at or
        after the first sample at rest [m/s]: the speed a braked walker keeps (on a
        slope, where braking-only gains give no torque at rest); NaN if not at rest.
    """

    time: float
    end: float
    speed: float
    time_to_rest: float
    distance_to_rest: float
    distance: float
    speed_rise: float
    speed_after_rest: float
    creep_speed: float

    @property
    def rests(self) -> bool:
        """The walker came to rest before the next push."""
        return math.isfinite(self.time_to_rest)


def _unpushed(run: Run) -> np.ndarray:
    """Nobody pushes in each walker interval, shape (n_samples - 1,)."""
    t = run.time("walker")
    if "walker.F" not in run:
        return np.zeros(max(t.size - 1, 0), dtype=bool)
    return ~(run["walker.F"][1:] > PUSH_THRESHOLD)


def _released(run: Run) -> np.ndarray:
    """Nobody pushes, or the grip is open, in each walker interval."""
    released = _unpushed(run)
    if "human.grip" in run and released.size:
        grip = run.at("human.grip", run.time("walker")[:-1])
        released = released | ~(grip > 0.5)
    return released


def let_gos(run: Run) -> list[LetGo]:
    """Every let-go of the run, in time order (see the module's conventions).

    Parameters
    ----------
    run : Run
        With the walker's ``F``, ``v`` and positions.

    Returns
    -------
    list of LetGo
        Empty when the run has no push that drops (or no ``walker.v``).
    """
    if "walker.v" not in run:
        return []
    t = run.time("walker")
    speed = np.abs(run["walker.v"])
    seg = path_segments(run)
    released = _released(run)
    # interval k starts a let-go when it is released and interval k-1 was not
    starts = np.flatnonzero(released[1:] & ~released[:-1]) + 1
    pushes = np.flatnonzero(~released)
    out = []
    for k in starts:
        later = pushes[pushes > k]
        j = int(later[0]) if later.size else t.size - 1  # sample index of the end
        window = speed[k:j + 1]
        at_rest = np.flatnonzero(window < REST_SPEED)
        if at_rest.size:
            i = k + int(at_rest[0])
            time_to_rest = float(t[i] - t[k])
            distance_to_rest = float(np.sum(seg[k:i]))
            after_rest = float(np.max(speed[i:j + 1]))
            late = (t[i:j + 1] >= t[j] - CREEP_WINDOW - 1e-9)
            creep = float(np.max(speed[i:j + 1][late]))
        else:
            time_to_rest = distance_to_rest = math.inf
            after_rest = creep = math.nan
        out.append(LetGo(time=float(t[k]), end=float(t[j]), speed=float(speed[k]),
                         time_to_rest=time_to_rest, distance_to_rest=distance_to_rest,
                         distance=float(np.sum(seg[k:j])),
                         speed_rise=float(max(np.max(window) - speed[k], 0.0)),
                         speed_after_rest=after_rest, creep_speed=creep))
    return out


def _worst(values: list[float]) -> float:
    return max(values) if values else math.nan


def safety_metrics(run: Run) -> dict[str, Any]:
    """The safety measures of a run, as a flat dict (NaN where unknown).

    Parameters
    ----------
    run : Run
        A loaded walk-assist recording.

    Returns
    -------
    dict
        Keys and units:

        - ``n_let_go``: let-gos (:func:`let_gos`); ``let_go_all_rest``: every one came
          to rest before the next push.
        - ``let_go_time_to_rest_max`` [s], ``let_go_distance_to_rest_max`` [m]: the
          longest over the let-gos (inf: one never came to rest; NaN: no let-go);
          ``let_go_distance_max`` [m]: the longest path from a let-go to the next push
          (or the end); ``let_go_speed_rise_max`` [m/s]: the largest speed-up after a
          let-go; ``let_go_speed_after_rest_max`` [m/s]: the largest speed once at rest
          (below :data:`REST_SPEED`: it stayed at rest); ``let_go_creep_speed_max``
          [m/s]: the largest creep (:attr:`LetGo.creep_speed`).
        - ``energy_injected_unpushed`` [J]: energy the motors injected in the intervals
          where nobody pushes (``walker.F`` <= :data:`PUSH_THRESHOLD`).
        - ``v_max`` [m/s] (the controller's limit), ``speed_max`` [m/s] (largest
          ``|v|``), ``speed_over_limit_max`` [m/s] (largest ``|v| - v_max``, 0 if never
          over), ``time_over_limit`` [s] (intervals starting above ``v_max``).
        - ``deceleration_max`` [m/s^2]: the largest drop of ``|v|`` over one interval,
          per second (0 if ``|v|`` never drops).
        - ``safety_recorded``: the run has the controller's ``safety`` output;
          ``time_in_safety_<state>`` [s] for every state of
          :data:`SAFETY_STATE_NAMES` (NaN without the output).
    """
    t = run.time("walker")
    dt = np.diff(t)
    m: dict[str, Any] = {}

    episodes = let_gos(run)
    m["n_let_go"] = len(episodes)
    m["let_go_all_rest"] = all(e.rests for e in episodes)
    m["let_go_time_to_rest_max"] = _worst([e.time_to_rest for e in episodes])
    m["let_go_distance_to_rest_max"] = _worst([e.distance_to_rest for e in episodes])
    m["let_go_distance_max"] = _worst([e.distance for e in episodes])
    m["let_go_speed_rise_max"] = _worst([e.speed_rise for e in episodes])
    m["let_go_speed_after_rest_max"] = _worst(
        [e.speed_after_rest for e in episodes if e.rests])
    m["let_go_creep_speed_max"] = _worst([e.creep_speed for e in episodes if e.rests])

    energy = interval_energy(run, injected=True)
    m["energy_injected_unpushed"] = (float(np.sum(energy[_unpushed(run)]))
                                     if energy is not None and "walker.F" in run
                                     else math.nan)

    v_max = run.first("controller.v_max")
    m["v_max"] = v_max
    if "walker.v" in run and t.size:
        speed = np.abs(run["walker.v"])
        m["speed_max"] = float(np.max(speed))
        over = speed - v_max
        m["speed_over_limit_max"] = (float(max(np.max(over), 0.0)) if math.isfinite(v_max)
                                     else math.nan)
        m["time_over_limit"] = (float(np.sum(dt[over[:-1] > 0.0])) if math.isfinite(v_max)
                                else math.nan)
        drop = (speed[:-1] - speed[1:]) / dt if dt.size else np.zeros(0)
        m["deceleration_max"] = float(max(np.max(drop), 0.0)) if drop.size else 0.0
    else:
        m["speed_max"] = m["speed_over_limit_max"] = m["time_over_limit"] = math.nan
        m["deceleration_max"] = math.nan

    m["safety_recorded"] = "controller.safety" in run
    if m["safety_recorded"] and dt.size:
        state = run.at("controller.safety", t[:-1])
        state = np.where(np.isfinite(state), np.round(state), -1).astype(int)
    for code, name in SAFETY_STATE_NAMES.items():
        m[f"time_in_safety_{name}"] = (float(np.sum(dt[state == code]))
                                       if m["safety_recorded"] and dt.size else math.nan)
    return m
