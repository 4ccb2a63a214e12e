"""Scalar metrics of a recorded run, as one flat dict.

Conventions, so that every number can be checked by hand:

- The walker's samples ``t_0 .. t_n`` cut the run into intervals ``[t_k, t_k+1)``.
  Everything that happens over an interval is attributed to its left sample: the
  controller's outputs at ``t_k`` (mode, gains) are what the walker uses during the
  interval (zero-order hold), and time-weighted statistics use the value at ``t_k``.
- The run has *reached its goal* when it ends within the tolerance of
  :mod:`walkassist.models.goal` (the same test as the run summary's). The *goal time*
  is the first sample where the controller reports ``mode`` 4 (done) or ``done`` true;
  statistics "before the goal" use the intervals that start before that time (the
  whole run if the controller never reports done).
- Distance is the length of the polygon through the logged positions (x, y, z).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from ..models.controller.mpc import ControllerMode
from ..models.goal import goal_errors, within_tolerance
from ..recording.reader import Run, load_run

__all__ = ["MODE_NAMES", "WALK_ASSIST_COMPONENTS", "compute_metrics", "load_walk_assist_run",
           "mode_intervals", "path_segments", "interval_energy", "format_value"]

#: The components whose channels a walk-assist run is analysed from; the walker's is
#: required.
WALK_ASSIST_COMPONENTS = ("walker", "human", "controller")

#: Controller mode codes (:class:`~walkassist.models.controller.mpc.ControllerMode`)
#: and their names in metric keys and summaries (``passive``, ``active``, ...).
MODE_NAMES: dict[int, str] = {int(m): m.name.lower() for m in ControllerMode}

_NAN = math.nan


def load_walk_assist_run(path: str | os.PathLike) -> Run:
    """The walk-assist components of a recorded run (:data:`WALK_ASSIST_COMPONENTS`).

    Raises
    ------
    RecordingError
        The file is missing, not MCAP, or has no ``/walker`` channel with messages
        ("not a walkassist recording").
    """
    return load_run(path, components=WALK_ASSIST_COMPONENTS, required=("walker",))


def _goal_time(run: Run) -> float:
    """First time [s] the controller reports done, NaN if never."""
    if "controller" not in run.components:
        return _NAN
    t = run.time("controller")
    done = np.zeros(t.shape, dtype=bool)
    if "controller.mode" in run:
        done |= np.round(run["controller.mode"]) == 4
    if "controller.done" in run:
        done |= np.nan_to_num(run["controller.done"]) > 0.5
    hits = np.flatnonzero(done)
    return float(t[hits[0]]) if hits.size else _NAN


def mode_intervals(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """The controller mode of each walker interval.

    Returns
    -------
    dt : ndarray, shape (n_samples - 1,)
        Interval lengths [s].
    mode : ndarray of int, shape (n_samples - 1,)
        The mode at the left end of each interval (-1 where unknown).
    """
    t = run.time("walker")
    dt = np.diff(t)
    if "controller.mode" not in run:
        return dt, np.full(dt.shape, -1, dtype=int)
    mode = run.at("controller.mode", t[:-1])
    return dt, np.where(np.isfinite(mode), np.round(mode), -1).astype(int)


def format_value(value: Any) -> str:
    """A metric value for a table: 4 significant digits, ``-`` for NaN."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if math.isinf(value):
            return "inf"
        return f"{value:.4g}"
    return str(value)


def path_segments(run: Run) -> np.ndarray:
    """Length of each walker interval's path [m], shape (n_samples - 1,): the distance
    between consecutive logged positions (x, y, z); zeros without positions."""
    t = run.time("walker")
    pos = [run[f"walker.{c}"] for c in ("x", "y") if f"walker.{c}" in run]
    if "walker.z" in run:
        pos.append(np.nan_to_num(run["walker.z"]))
    if len(pos) < 2 or t.size < 2:
        return np.zeros(max(t.size - 1, 0))
    return np.sqrt(sum(np.diff(p) ** 2 for p in pos))


def interval_energy(run: Run, *, injected: bool) -> np.ndarray | None:
    """Energy the wheel motors inject (``injected``) or dissipate in each walker
    interval [J], shape (n_samples - 1,); None when the run has neither.

    From the walker's cumulative ``E_injected`` / ``E_dissipated`` where recorded, else
    from its brake power ``P_brake`` [W] (positive: injected) held over the interval.
    """
    t = run.time("walker")
    key = "walker.E_injected" if injected else "walker.E_dissipated"
    if key in run:
        return np.diff(run[key])
    if "walker.P_brake" in run:
        p = run["walker.P_brake"][:-1]
        return np.maximum((1.0 if injected else -1.0) * p, 0.0) * np.diff(t)
    return None


def _weighted_stats(values: np.ndarray, dt: np.ndarray) -> dict[str, float]:
    ok = np.isfinite(values)
    if not np.any(ok) or dt[ok].sum() <= 0.0:
        return {"mean": _NAN, "std": _NAN, "rms": _NAN, "min": _NAN, "max": _NAN}
    v, w = values[ok], dt[ok]
    mean = float(np.sum(v * w) / np.sum(w))
    return {
        "mean": mean,
        "std": float(math.sqrt(max(np.sum((v - mean) ** 2 * w) / np.sum(w), 0.0))),
        "rms": float(math.sqrt(np.sum(v * v * w) / np.sum(w))),
        "min": float(np.min(v)),
        "max": float(np.max(v)),
    }


def _replan_metrics(run: Run) -> dict[str, Any]:
    out: dict[str, Any] = {"n_replans": 0, "replan_latency_median": _NAN,
                           "replan_latency_p95": _NAN, "replan_latency_max": _NAN,
                           "n_infeasible_replans": 0, "n_fallback_replans": 0}
    if "controller" not in run.components:
        return out
    n = len(run.components["controller"])
    if "controller.replan_count" in run:
        count = np.nan_to_num(run["controller.replan_count"])
        increase = np.diff(np.concatenate([[0.0], count]))
        replans = np.flatnonzero(increase > 0)
        out["n_replans"] = int(round(count.max())) if n else 0
    elif "controller.solve_time" in run:
        replans = np.flatnonzero(np.nan_to_num(run["controller.solve_time"]) > 0)
        out["n_replans"] = int(replans.size)
    else:
        replans = np.zeros(0, dtype=int)
    if replans.size and "controller.solve_time" in run:
        latency = run["controller.solve_time"][replans]
        latency = latency[np.isfinite(latency)]
        if latency.size:
            out["replan_latency_median"] = float(np.median(latency))
            out["replan_latency_p95"] = float(np.percentile(latency, 95))
            out["replan_latency_max"] = float(np.max(latency))
    if replans.size and "controller.feasibility_margin" in run:
        out["n_infeasible_replans"] = int(np.sum(run["controller.feasibility_margin"][replans] < 0))
    if "controller.fallback_count" in run and n:
        out["n_fallback_replans"] = int(round(np.nanmax(run["controller.fallback_count"])))
    return out


def compute_metrics(run: Run) -> dict[str, Any]:
    """Every scalar metric of a run, as a flat dict (JSON-ready; NaN where unknown).

    Parameters
    ----------
    run : Run
        A loaded recording (:func:`~walkassist.recording.reader.load_run`).

    Returns
    -------
    dict of str to float, int, bool or str
        Keys and units:

        - ``duration`` [s], ``n_steps``, ``step_size`` [s], ``truncated``.
        - ``goal_x``, ``goal_y`` [m], ``goal_theta`` [rad], ``goal_v`` [m/s].
        - ``final_x``, ``final_y`` [m], ``final_theta`` [rad], ``final_v`` [m/s].
        - ``final_position_error`` [m] (planar distance to the goal),
          ``final_heading_error`` [rad] (wrapped, signed: theta - goal_theta).
        - ``reached_goal`` (ended within :data:`~walkassist.models.goal.POSITION_TOLERANCE`
          and :data:`~walkassist.models.goal.HEADING_TOLERANCE` of the goal),
          ``time_to_goal`` [s] (when the controller reported done; NaN if never).
        - ``time_in_<mode>`` [s] and ``distance_in_<mode>`` [m] for every mode of
          :data:`MODE_NAMES`; ``passive_time_fraction`` (passive and passive free
          heading over the time before the goal), ``path_length`` [m].
        - ``energy_dissipated``, ``energy_injected`` [J] by the wheel motors.
        - ``tau_max`` [N m] (limit), ``tau_peak_r``, ``tau_peak_l`` [N m] (max |tau|),
          ``tau_peak_ratio`` (largest peak over the limit), ``time_at_torque_limit`` [s].
        - ``speed_error_rms``, ``speed_error_max`` [m/s]: v - goal_v before the goal.
        - ``F_mean``, ``F_std``, ``F_rms``, ``F_min``, ``F_max`` [N]: the user force.
        - ``n_replans``, ``replan_latency_median``, ``replan_latency_p95``,
          ``replan_latency_max`` [s] (the controller's ``solve_time`` at re-plans),
          ``n_infeasible_replans`` (re-plans with a negative feasibility margin),
          ``n_fallback_replans``.
    """
    t = run.time("walker")
    n = t.size
    m: dict[str, Any] = {
        "duration": float(t[-1] - t[0]) if n else 0.0,
        "n_steps": max(n - 1, 0),
        "step_size": run.step_size,
        "truncated": bool(run.truncated),
    }
    for name in ("goal_x", "goal_y", "goal_theta", "goal_v"):
        m[name] = run.first(f"controller.{name}")
    if not math.isfinite(m["goal_v"]):
        m["goal_v"] = run.first("walker.v_start")

    def last(key):
        return float(run[key][-1]) if key in run and n else _NAN

    for name in ("x", "y", "theta", "v"):
        m[f"final_{name}"] = last(f"walker.{name}")
    m["final_position_error"], m["final_heading_error"] = goal_errors(
        m["final_x"], m["final_y"], m["final_theta"], m["goal_x"], m["goal_y"],
        m["goal_theta"])
    m["reached_goal"] = within_tolerance(m["final_position_error"],
                                         m["final_heading_error"])
    t_goal = _goal_time(run)
    m["time_to_goal"] = float(t_goal - t[0]) if math.isfinite(t_goal) and n else _NAN

    # -- modes, distance ------------------------------------------------------
    dt, mode = mode_intervals(run)
    seg = path_segments(run)
    m["path_length"] = float(np.sum(seg))
    for code, name in MODE_NAMES.items():
        sel = mode == code
        m[f"time_in_{name}"] = float(np.sum(dt[sel]))
        m[f"distance_in_{name}"] = float(np.sum(seg[sel]))
    before = t[:-1] < t_goal if math.isfinite(t_goal) else np.ones(dt.shape, dtype=bool)
    t_before = float(np.sum(dt[before]))
    passive = before & ((mode == 0) | (mode == 1))
    m["passive_time_fraction"] = float(np.sum(dt[passive]) / t_before) if t_before > 0 else _NAN

    # -- energy ----------------------------------------------------------------
    for name, injected in (("energy_dissipated", False), ("energy_injected", True)):
        energy = interval_energy(run, injected=injected)
        m[name] = float(np.sum(energy)) if energy is not None and n else _NAN

    # -- torques ---------------------------------------------------------------
    tau_max = run.first("walker.tau_max")
    m["tau_max"] = tau_max
    peaks = []
    at_limit = np.zeros(dt.shape, dtype=bool)
    for side in ("r", "l"):
        key = f"walker.tau_{side}"
        if key in run and n:
            tau = np.abs(run[key])
            m[f"tau_peak_{side}"] = float(np.nanmax(tau))
            peaks.append(m[f"tau_peak_{side}"])
            if math.isfinite(tau_max) and tau_max > 0:
                at_limit |= tau[:-1] >= tau_max * (1.0 - 1e-6)
        else:
            m[f"tau_peak_{side}"] = _NAN
    m["tau_peak_ratio"] = (max(peaks) / tau_max if peaks and math.isfinite(tau_max)
                           and tau_max > 0 else _NAN)
    m["time_at_torque_limit"] = float(np.sum(dt[at_limit]))

    # -- speed tracking, user force ------------------------------------------
    if "walker.v" in run and n > 1 and math.isfinite(m["goal_v"]):
        err = run["walker.v"][:-1][before] - m["goal_v"]
        stats = _weighted_stats(err, dt[before])
        m["speed_error_rms"] = stats["rms"]
        m["speed_error_max"] = float(np.max(np.abs(err))) if err.size else _NAN
    else:
        m["speed_error_rms"] = m["speed_error_max"] = _NAN
    if "human.F" in run and n > 1:
        values = run.at("human.F", t[:-1])[before]
        stats = _weighted_stats(values, dt[before])
    elif "walker.F" in run and n > 1:
        # an input: the value of the interval [t_k, t_k+1) is logged at t_k+1
        values = run["walker.F"][1:][before]
        stats = _weighted_stats(values, dt[before])
    else:
        stats = _weighted_stats(np.zeros(0), np.zeros(0))
    for name, value in stats.items():
        m[f"F_{name}"] = value

    m.update(_replan_metrics(run))
    return m
