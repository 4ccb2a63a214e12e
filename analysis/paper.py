"""The paper's section VI beside this system: figures and a claims table.

``python -m walkassist.analysis.paper RUNS_DIR [--out DIR]`` reads the four paper
scenarios recorded as ``RUNS_DIR/<scenario>.mcap`` (``make paper`` records them with
``walkassist run``), writes a full report per run (:func:`~.report.analyze`), the
overlay of the three flat runs (Fig. 7), and ``claims.md`` / ``claims.json``: every
claim of the paper's section VI, what this system does, whether that reproduces the
claim, and why.

Each claim is turned into a test on the recorded numbers with a stated threshold (the
paper gives none); a claim whose scenario was not recorded is reported as not checked.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import asdict, dataclass
from typing import Callable, Mapping

import numpy as np

from ..errors import WalkassistError
from . import figures
from .metrics import compute_metrics, load_walk_assist_run
from ..recording.reader import Run
from .report import METRIC_UNITS, analyze, format_value, json_ready

__all__ = ["SCENARIOS", "Claim", "ClaimResult", "CLAIMS", "check_claims", "write_paper",
           "main"]

#: The paper's runs: f_m = 6, 10, 16 N on flat ground, 16 N on the h = 0.2 m slope.
SCENARIOS = ("paper-flat-6", "paper-flat-10", "paper-flat-16", "paper-slope-16")

#: Thresholds that turn the paper's words into tests (the paper states none).
SPEED_RMS_OK = 0.1      # "almost constant speed of 1 m/s": rms |v - 1| below this [m/s]
POSITION_OK = 0.1       # "reaches the final point accurately" [m]
HEADING_OK = 0.05       # "accurately steering ... to the heading angle of the goal" [rad]

_CAVEAT = ("the paper leaves its cost function J and its torque limit tau_m unstated, so "
           "this controller's objective and limit are choices, not the paper's")


@dataclass(frozen=True)
class ClaimResult:
    """One row of the claims table.

    Attributes
    ----------
    number : int
    claim : str
        The paper's words (section VI).
    figure : str
    scenarios : str
    observed : str
        What this system does, with numbers.
    reproduced : bool or None
        None when the scenario was not recorded.
    why : str
    """

    number: int
    claim: str
    figure: str
    scenarios: str
    observed: str
    reproduced: bool | None
    why: str


@dataclass(frozen=True)
class Claim:
    """A claim and the function that checks it: ``check(runs, metrics) -> (ok, observed, why)``."""

    claim: str
    figure: str
    scenarios: tuple[str, ...]
    check: Callable[[Mapping[str, Run], Mapping[str, dict]], tuple[bool, str, str]]


def _mode_at_walker(run: Run) -> np.ndarray:
    t = run.time("walker")
    if "controller.mode" not in run:
        return np.full(t.shape, -1)
    return np.round(run.at("controller.mode", t)).astype(int)


def _active_mask(run: Run) -> tuple[np.ndarray, np.ndarray]:
    t = run.time("walker")
    mode = _mode_at_walker(run)[:-1]
    return np.diff(t), (mode == 2) | (mode == 3)


def _active_time(run: Run) -> float:
    """Time in the active or the fallback mode [s]."""
    dt, active = _active_mask(run)
    return float(np.sum(dt[active]))


def _f(value: float, digits: str = ".3g") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return format(value + 0.0, digits)  # + 0.0: no "-0"


def _why_passive_suffices(run: Run, m: dict) -> str:
    """Why a run never needs the active mode, with its numbers."""
    push = float(np.nanmin(run["human.F"][1:])) if "human.F" in run else math.nan
    fg = float(np.nanmax(run["walker.F_g"])) if "walker.F_g" in run else 0.0
    return (f"every re-plan found a passive plan ({m['n_replans']} re-plans, "
            f"{m['n_infeasible_replans']} infeasible, {m['n_fallback_replans']} fallbacks): "
            f"the push never drops below {_f(push)} N while the gravity force along the "
            f"path peaks at {_f(max(fg, 0.0))} N, so braking alone (K >= 0) can hold "
            f"1 m/s and steer; the torque stays at {_f(100 * m['tau_peak_ratio'], '.0f')} % "
            f"of the limit. The paper's active phases must come from its unstated J "
            f"(e.g. a time or effort term) or a smaller tau_m")


def _claim_mostly_passive(runs, metrics):
    run, m = runs["paper-flat-10"], metrics["paper-flat-10"]
    dt, active = _active_mask(run)
    t = run.time("walker")
    t_end = m["time_to_goal"] + t[0] if m["reached_goal"] else t[-1]
    late = t[:-1] >= t[0] + 0.75 * (t_end - t[0])
    active_time = float(np.sum(dt[active]))
    late_share = float(np.sum(dt[active & late]) / active_time) if active_time > 0 else math.nan
    passive = m["passive_time_fraction"]
    ok = passive >= 0.5 and active_time > 0 and late_share >= 0.5
    observed = (f"passive {100 * passive:.0f} % of the time before the goal; active/fallback "
                f"{active_time:.2f} s, of which {_f(100 * late_share, '.0f')} % in the last "
                f"quarter of the run")
    if ok:
        why = "the cascade passive -> free heading -> active runs as section V describes"
    elif active_time == 0:
        why = _why_passive_suffices(run, m)
    elif passive < 0.5:
        why = "passive plans are infeasible for most of the run here; " + _CAVEAT
    else:
        why = "the active mode is used early, not for the final approach; " + _CAVEAT
    return ok, observed, why


def _claim_constant_speed(runs, metrics):
    m = metrics["paper-flat-10"]
    ok = m["speed_error_rms"] <= SPEED_RMS_OK
    observed = (f"rms |v - {m['goal_v']:.3g}| = {_f(m['speed_error_rms'])} m/s, max "
                f"{_f(m['speed_error_max'])} m/s (threshold {SPEED_RMS_OK} m/s rms)")
    why = ("the plans keep v near the boundary speed 1 m/s" if ok else
           "the planned speed profile departs from 1 m/s (the paper's J is unstated; this "
           "objective does not penalise speed deviations enough)")
    return ok, observed, why


def _claim_heading_with_torque(runs, metrics):
    run, m = runs["paper-flat-10"], metrics["paper-flat-10"]
    dt, active = _active_mask(run)
    tau = np.maximum(np.abs(run["walker.tau_r"]), np.abs(run["walker.tau_l"]))[:-1]
    peak_active = float(np.max(tau[active])) if np.any(active) else math.nan
    peak_passive = float(np.max(tau[~active])) if np.any(~active) else math.nan
    heading = abs(m["final_heading_error"])
    ok = (heading <= HEADING_OK and np.any(active) and peak_active > peak_passive)
    observed = (f"final heading error {_f(heading)} rad (threshold {HEADING_OK}); peak "
                f"|tau| {_f(peak_active)} N m in active vs {_f(peak_passive)} N m passive "
                f"(limit {_f(m['tau_max'])} N m)")
    if ok:
        why = "the active end-game plans turn the walker onto the goal heading with large torques"
    elif not np.any(active):
        why = ("the goal heading is reached passively (final error "
               f"{_f(heading)} rad), without an active segment: " + _why_passive_suffices(run, m))
    else:
        why = "the heading error or the torque comparison misses the claim; " + _CAVEAT
    return bool(ok), observed, why


def _claim_large_force_accurate(runs, metrics):
    m = metrics["paper-flat-16"]
    dt, active = _active_mask(runs["paper-flat-16"])
    active_time = float(np.sum(dt[active]))
    ok = (m["reached_goal"] and m["final_position_error"] <= POSITION_OK
          and abs(m["final_heading_error"]) <= HEADING_OK)
    observed = (f"reached goal: {'yes' if m['reached_goal'] else 'no'}; position error "
                f"{_f(m['final_position_error'])} m, heading error "
                f"{_f(m['final_heading_error'])} rad; active/fallback {active_time:.2f} s")
    why = ("with 16 N the user's push suffices for an accurate passive approach"
           if ok else "the 16 N run misses the goal tolerance; " + _CAVEAT)
    return bool(ok), observed, why


def _claim_small_force_needs_active(runs, metrics):
    parts, ok = [], True
    for name in ("paper-flat-6", "paper-flat-10"):
        m = metrics[name]
        dt, active = _active_mask(runs[name])
        active_time = float(np.sum(dt[active]))
        parts.append(f"{name}: active/fallback {active_time:.2f} s, reached goal "
                     f"{'yes' if m['reached_goal'] else 'no'} "
                     f"({_f(m['final_position_error'])} m)")
        ok &= active_time > 0 and m["reached_goal"]
    if ok:
        why = "both small-force runs switch to the active mode and reach the goal"
    else:
        name = min(("paper-flat-6", "paper-flat-10"), key=lambda n: metrics[n]["F_min"])
        why = (f"the small-force runs reach the goal passively; {name}: "
               + _why_passive_suffices(runs[name], metrics[name]))
    return bool(ok), "; ".join(parts), why


def _claim_slope_active_near_y3(runs, metrics):
    run, m = runs["paper-slope-16"], metrics["paper-slope-16"]
    dt, active = _active_mask(run)
    y = run["walker.y"][:-1]
    near = (y >= 2.0) & (y <= 4.0)
    active_time = float(np.sum(dt[active]))
    share = float(np.sum(dt[active & near]) / active_time) if active_time > 0 else math.nan
    fg = run["walker.F_g"] if "walker.F_g" in run else np.full(run.time().shape, math.nan)
    ok = active_time > 0 and share >= 0.5
    observed = (f"active/fallback {active_time:.2f} s, {_f(100 * share, '.0f')} % of it at "
                f"2 m <= y <= 4 m; peak F_g {_f(float(np.nanmax(fg)))} N")
    if ok:
        why = ("the hill's gravity force F_g exceeds what braking alone can balance with "
               "a 16 N push")
    elif active_time == 0:
        why = ("the path crosses the hill at a shallow heading (F_g = m g sin(theta) "
               "sin(alpha), about 24 N only when walking straight up the steepest part): " +
               _why_passive_suffices(run, m))
    else:
        why = "the active mode is used away from the hill's steepest part; " + _CAVEAT
    return bool(ok), observed, why


def _claim_slope_positive_torque(runs, metrics):
    run, m = runs["paper-slope-16"], metrics["paper-slope-16"]
    tau = np.maximum(run["walker.tau_r"], run["walker.tau_l"])
    ok = float(np.max(tau)) > 0 and m["energy_injected"] > 0
    observed = (f"max tau {_f(float(np.max(tau)))} N m; energy injected "
                f"{_f(m['energy_injected'])} J, dissipated {_f(m['energy_dissipated'])} J")
    why = ("the motors drive (tau w > 0) on the hill" if ok else
           "no active segment on the slope (claim 6), so the motors only brake")
    return bool(ok), observed, why


def _claim_slope_constant_speed(runs, metrics):
    m = metrics["paper-slope-16"]
    ok = m["reached_goal"] and m["speed_error_rms"] <= SPEED_RMS_OK
    observed = (f"reached goal: {'yes' if m['reached_goal'] else 'no'}; rms |v - 1| "
                f"{_f(m['speed_error_rms'])} m/s, max {_f(m['speed_error_max'])} m/s")
    why = ("the passive/active cascade holds the speed on the slope" if ok else
           "the speed is not held near 1 m/s on the slope or the goal is missed; " + _CAVEAT)
    return bool(ok), observed, why


def _claim_constant_speed_band(runs, metrics):
    """Claim 10: the same runs with the plans' speed held in a hard band (``-band``)."""
    parts, ok, active_total = [], True, 0.0
    for name in SCENARIOS:
        band = f"{name}-band"
        if band not in runs:
            return None, "not recorded (make paper records the -band runs)", "not checked"
        m, run = metrics[band], runs[band]
        active_time = _active_time(run)
        active_total += active_time
        parts.append(f"{name}: active/fallback {active_time:.2f} s (without the band "
                     f"{_active_time(runs[name]):.2f} s), max |v - 1| "
                     f"{_f(m['speed_error_max'])} m/s, goal {_f(m['final_position_error'])} m")
        ok &= bool(m["reached_goal"])
    why = ("with the band every run still reaches the goal; " +
           ("it needs no active mode: braking alone holds the planned speed within the band "
            "(the walker's own speed leaves it by the user's force ripple, which the plans "
            "hold constant)" if active_total == 0.0 else
            "the band moves part of the run into the active mode"))
    return bool(ok), "; ".join(parts), why


def _claim_all_reach_goal(runs, metrics):
    parts, ok = [], True
    for name in SCENARIOS:
        m = metrics[name]
        good = m["reached_goal"] and m["final_position_error"] <= POSITION_OK
        ok &= bool(good)
        parts.append(f"{name}: {_f(m['final_position_error'])} m")
    why = ("every paper run ends within the tolerance" if ok else
           "at least one run ends outside the tolerance; " + _CAVEAT)
    return bool(ok), "final position error " + "; ".join(parts) + \
        f" (threshold {POSITION_OK} m)", why


#: Section VI (and the conclusion it supports), claim by claim.
CLAIMS = (
    Claim("Passive mode is mostly used during the maneuver and the active mode is used for "
          "approaching the target (f_m = 10 N).", "Fig. 4", ("paper-flat-10",),
          _claim_mostly_passive),
    Claim("The robot is almost controlled with a constant speed of 1 m/s (f_m = 10 N).",
          "Fig. 5", ("paper-flat-10",), _claim_constant_speed),
    Claim("Approaching the goal, the active mode with a large torque steers the robot "
          "accurately to the goal heading.", "Fig. 5, 6", ("paper-flat-10",),
          _claim_heading_with_torque),
    Claim("With a large force (f_m = 16 N) the robot reaches the final point accurately.",
          "Fig. 7", ("paper-flat-16",), _claim_large_force_accurate),
    Claim("With a small force (f_m = 6, 10 N) the robot requires the passive/active mode "
          "to reach the goal.", "Fig. 7", ("paper-flat-6", "paper-flat-10"),
          _claim_small_force_needs_active),
    Claim("On the slope (h = 0.2 m, f_m = 16 N) the active mode is used around y = 3 m due "
          "to the large slope angle and gravity force F_g.", "Fig. 8, 10",
          ("paper-slope-16",), _claim_slope_active_near_y3),
    Claim("On the slope, positive torques are applied by the walker.", "Fig. 10",
          ("paper-slope-16",), _claim_slope_positive_torque),
    Claim("The passive/active control helps the user walk the slope at a constant speed.",
          "Fig. 9", ("paper-slope-16",), _claim_slope_constant_speed),
    Claim("The walker accurately guides the user to the goal (all runs; conclusion).",
          "Fig. 4, 7, 8", SCENARIOS, _claim_all_reach_goal),
    Claim("In both modes the walker is controlled to maintain a constant walking speed "
          "(here as a hard band of the planned speed, controller.speed_band = 0.02 m/s).",
          "Sec. I", SCENARIOS, _claim_constant_speed_band),
)


def check_claims(runs: Mapping[str, Run], metrics: Mapping[str, dict] | None = None
                 ) -> list[ClaimResult]:
    """Evaluate :data:`CLAIMS` on the recorded runs (by scenario name)."""
    metrics = dict(metrics or {})
    for name, run in runs.items():
        metrics.setdefault(name, compute_metrics(run))
    rows = []
    for number, claim in enumerate(CLAIMS, start=1):
        missing = [s for s in claim.scenarios if s not in runs]
        if missing:
            rows.append(ClaimResult(number, claim.claim, claim.figure, ", ".join(claim.scenarios),
                                    "not recorded: " + ", ".join(missing), None,
                                    "run `make paper` to record every paper scenario"))
            continue
        ok, observed, why = claim.check(runs, metrics)
        rows.append(ClaimResult(number, claim.claim, claim.figure, ", ".join(claim.scenarios),
                                observed, None if ok is None else bool(ok), why))
    return rows


def _claims_markdown(rows: list[ClaimResult], metrics: Mapping[str, dict]) -> list[str]:
    n_ok = sum(r.reproduced is True for r in rows)
    lines = ["# The paper's claims (section VI) beside this system", "",
             f"{n_ok} of {len(rows)} claims reproduced. Thresholds (the paper states none): "
             f"speed rms <= {SPEED_RMS_OK} m/s, position <= {POSITION_OK} m, heading <= "
             f"{HEADING_OK} rad. Note: {_CAVEAT}.", "",
             "| # | the paper says | figure | scenario | this system | reproduced | why |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        verdict = {True: "**yes**", False: "**no**", None: "not checked"}[r.reproduced]
        observed, why = (text.replace("|", "\\|") for text in (r.observed, r.why))
        lines.append(f"| {r.number} | {r.claim} | {r.figure} | {r.scenarios} | {observed} "
                     f"| {verdict} | {why} |")  # a | in a cell (|v - 1|) escaped
    keys = ("reached_goal", "time_to_goal", "final_position_error", "final_heading_error",
            "passive_time_fraction", "time_in_active", "energy_dissipated", "energy_injected",
            "tau_peak_ratio", "speed_error_rms", "replan_latency_median", "replan_latency_p95",
            "n_fallback_replans")
    names = [n for n in SCENARIOS if n in metrics]

    lines += ["", "## The four runs", "",
              "| metric | unit | " + " | ".join(names) + " |",
              "|" + "---|" * (2 + len(names))]
    for key in keys:
        lines.append(f"| `{key}` | {METRIC_UNITS.get(key, '')} | "
                     + " | ".join(format_value(metrics[n].get(key, math.nan)) for n in names)
                     + " |")
    lines += ["", "## Figures", "",
              "Fig. 7, the three flat runs overlaid: ![fig7](fig7_paths.png)", ""]
    for name in names:
        lines += [f"- `{name}`: [report]({name}/report.md), "
                  f"![path]({name}/path.png)"]
    return lines


def write_paper(runs_dir: str | os.PathLike, out_dir: str | os.PathLike) -> str:
    """Analyse the paper runs in ``runs_dir`` and write the claims table into ``out_dir``.

    Returns
    -------
    str
        The path of ``claims.md``.
    """
    runs_dir, out_dir = os.fspath(runs_dir), os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    runs, metrics = {}, {}
    for name in SCENARIOS:
        path = os.path.join(runs_dir, f"{name}.mcap")
        if not os.path.exists(path):
            continue
        report = analyze(path, os.path.join(out_dir, name))
        runs[name] = load_walk_assist_run(path)
        metrics[name] = report.metrics
        band = os.path.join(runs_dir, f"{name}-band.mcap")  # claim 10 (make paper)
        if os.path.exists(band):
            runs[f"{name}-band"] = load_walk_assist_run(band)
            metrics[f"{name}-band"] = compute_metrics(runs[f"{name}-band"])
    flat = [n for n in ("paper-flat-6", "paper-flat-10", "paper-flat-16") if n in runs]
    if flat:
        figures.plot_path([runs[n] for n in flat], os.path.join(out_dir, "fig7_paths.png"),
                          labels=[f"f_m = {n.rsplit('-', 1)[1]} N" for n in flat],
                          title="Paths with f_m = 6, 10 and 16 N, flat ground (paper Fig. 7)")
    rows = check_claims(runs, metrics)
    claims_md = os.path.join(out_dir, "claims.md")
    with open(claims_md, "w") as f:
        f.write("\n".join(_claims_markdown(rows, metrics)) + "\n")
    with open(os.path.join(out_dir, "claims.json"), "w") as f:
        json.dump(json_ready({"claims": [asdict(r) for r in rows], "metrics": metrics}), f,
                  indent=2, sort_keys=True)
    return claims_md


def main(argv: list[str] | None = None) -> int:
    """``python -m walkassist.analysis.paper RUNS_DIR [--out DIR]``."""
    parser = argparse.ArgumentParser(prog="python -m walkassist.analysis.paper",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("runs_dir", metavar="RUNS_DIR")
    parser.add_argument("-o", "--out", metavar="DIR", default=None,
                        help="default: RUNS_DIR/report")
    args = parser.parse_args(argv)
    try:
        path = write_paper(args.runs_dir, args.out or os.path.join(args.runs_dir, "report"))
    except WalkassistError as err:
        print(f"paper: error: {err}", file=sys.stderr)
        return err.exit_status
    print(f"claims: {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
