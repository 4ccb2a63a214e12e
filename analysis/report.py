"""The analysis report of a run: ``report.md``, the PNG figures and ``metrics.json``.

:func:`analyze` is what ``walkassist analyze`` runs: load the run (and the runs to
compare), compute the metrics and the three stability checks, draw the figures and
write them all into one folder.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..errors import RecordingError, WalkassistError
from . import figures, stability
from .fmu_check import fmu_cross_check
from .metrics import MODE_NAMES, compute_metrics, format_value, load_walk_assist_run
from .safety import SAFETY_METRIC_UNITS, SAFETY_STATE_NAMES, let_gos, safety_metrics
from ..recording.reader import Run

__all__ = ["Report", "analyze", "stability_summary", "METRIC_UNITS", "format_value",
           "json_ready"]

#: Unit of each metric key (keys absent here are dimensionless or counts).
METRIC_UNITS = {
    "duration": "s", "step_size": "s", "goal_x": "m", "goal_y": "m", "goal_theta": "rad",
    "goal_v": "m/s", "final_x": "m", "final_y": "m", "final_theta": "rad", "final_v": "m/s",
    "final_position_error": "m", "final_heading_error": "rad", "time_to_goal": "s",
    "path_length": "m", "energy_dissipated": "J", "energy_injected": "J", "tau_max": "N m",
    "tau_peak_r": "N m", "tau_peak_l": "N m", "time_at_torque_limit": "s",
    "speed_error_rms": "m/s", "speed_error_max": "m/s", "F_mean": "N", "F_std": "N",
    "F_rms": "N", "F_min": "N", "F_max": "N", "replan_latency_median": "s",
    "replan_latency_p95": "s", "replan_latency_max": "s",
}
for _name in MODE_NAMES.values():
    METRIC_UNITS[f"time_in_{_name}"] = "s"
    METRIC_UNITS[f"distance_in_{_name}"] = "m"
METRIC_UNITS.update(SAFETY_METRIC_UNITS)


def json_ready(value):
    """A copy of ``value`` that ``json.dump`` writes as strict JSON: NaN as null,
    infinities as ``"inf"``/``"-inf"``, numpy scalars as Python numbers."""
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        return json_ready(value.item())
    return value


@dataclass(frozen=True)
class Report:
    """Where :func:`analyze` wrote its output.

    Attributes
    ----------
    out_dir, report, metrics_json : str
    figures : dict of str to str
        Figure name -> PNG path.
    metrics : dict
        The run's metrics plus the stability summary (``stability_*`` keys).
    """

    out_dir: str
    report: str
    metrics_json: str
    figures: dict
    metrics: dict


def stability_summary(run: Run) -> tuple[dict[str, Any], dict[str, Any]]:
    """The three stability checks as flat metrics, and the full results.

    Returns
    -------
    flat : dict
        ``stability_plant_ok``, ``stability_plant_flagged_segments``,
        ``stability_max_speed_pole_real`` [1/s], ``stability_loop_*`` (NaN without a
        closed-loop user), ``stability_coupling_ok``, ``stability_coupling_rho``,
        ``stability_max_stable_step`` [s].
    details : dict
        ``plant`` (PlantStability), ``loop`` (LoopMargins or None), ``coupling``.
    """

    plant = stability.plant_stability(run)
    loop = stability.run_loop_margins(run)
    coupling = stability.coupling_stability(run)
    fmu_checks = {}
    for component in ("walker", "human"):
        try:
            fmu_checks[component] = fmu_cross_check(run, component)
        except WalkassistError as err:  # an FMU that fails to replay: say so, go on
            fmu_checks[component] = str(err)
    flat = {
        "stability_plant_ok": plant.ok,
        "stability_plant_flagged_segments": sum(not s.ok for s in plant.segments),
        "stability_max_speed_pole_real": float(np.max(plant.speed_poles.real)),
        "stability_loop_gain_margin": loop.gain_margin if loop else math.nan,
        "stability_loop_phase_margin": loop.phase_margin if loop else math.nan,
        "stability_coupling_algorithm": coupling.algorithm.value,
        "stability_coupling_ok": coupling.ok,
        "stability_coupling_rho": float(np.max(coupling.rho)),
        "stability_max_stable_step": float(np.min(coupling.max_stable_step)),
        "stability_fmu_check_max_rel_difference": max(
            (c.max_rel_difference for c in fmu_checks.values() if hasattr(c, "ok")),
            default=math.nan),
    }
    return flat, {"plant": plant, "loop": loop, "coupling": coupling, "fmu": fmu_checks}


def _metrics_table(metrics: dict, keys: Sequence[str] | None = None,
                   others: Sequence[dict] = (), names: Sequence[str] = ()) -> list[str]:
    keys = list(keys or metrics)
    head = "| metric | unit | " + " | ".join(["this run", *names]) + " |"
    lines = [head, "|" + "---|" * (3 + len(names))]
    for key in keys:
        row = [format_value(metrics.get(key, math.nan))]
        row += [format_value(o.get(key, math.nan)) for o in others]
        lines.append(f"| `{key}` | {METRIC_UNITS.get(key, '')} | " + " | ".join(row) + " |")
    return lines


def _stability_section(details: dict) -> list[str]:
    plant, loop, coupling = details["plant"], details["loop"], details["coupling"]
    lines = ["## Stability", "",
             "### 1. The walker under the logged gains", "",
             "Jacobian of the plant's own equations (eq. 12-14, "
             "`walkassist.models.walker.dynamics.derivatives`) at every logged state and "
             "gain; poles of the (v, omega) block. Passive segments must not gain energy "
             "(motor power <= 0, sym(diag(m, I33) A) <= 0); active segments with poles in "
             "the right half plane are flagged.", "",
             "| segment [s] | mode | max Re pole [1/s] | max motor power [W] | verdict |",
             "|---|---|---|---|---|"]
    for s in plant.segments:
        lines.append(f"| {s.t_start:.2f} - {s.t_end:.2f} | {MODE_NAMES.get(s.mode, s.mode)} | "
                     f"{s.max_speed_pole_real:.4g} | {s.max_motor_power:.4g} | "
                     f"{'ok' if s.ok else '**flagged**'}: {s.reason} |")
    lines += ["", "### 2. The user-walker loop", ""]
    if loop is None:
        lines.append("The run's user is open loop (its force depends on time only): "
                     "there is no user-walker loop to check.")
    else:
        lines += [f"Closed-loop user linearised at t = {loop.time:.2f} s; loop cut at the "
                  f"walker's speed, L(s) = {_tf_text(loop.loop)}.", "",
                  "- gain margin: " + (
                      f"{format_value(loop.gain_margin)} (phase crossover "
                      f"{format_value(loop.phase_crossover)} rad/s)"
                      if math.isfinite(loop.gain_margin) else
                      "inf (the phase does not cross -180 deg above 1e-3 rad/s)"),
                  "- phase margin: " + (
                      f"{format_value(loop.phase_margin)} deg (gain crossover "
                      f"{format_value(loop.gain_crossover)} rad/s)"
                      if math.isfinite(loop.phase_margin) else
                      "inf (|L| does not cross 1)"),
                  f"- closed-loop poles [1/s]: "
                  f"{', '.join(f'{p:.4g}' for p in loop.closed_loop_poles)}",
                  f"- verdict: {'stable' if loop.stable else '**unstable**'}"]
    lines += ["", "### 3. The co-simulation coupling", "",
              f"Algorithm {coupling.algorithm.value}, communication step "
              f"{coupling.step_size:.4g} s, zero-order hold. Components:", ""]
    lines += [f"- {n}" for n in coupling.notes]
    lines += ["", "| t [s] | rho (this algorithm) | rho (other algorithm) | "
              "rho exact exp(A H) | largest stable step [s] |", "|---|---|---|---|---|"]
    for k in range(coupling.times.size):
        lines.append(f"| {coupling.times[k]:.2f} | {coupling.rho[k]:.6f} | "
                     f"{coupling.rho_other[k]:.6f} | {coupling.rho_exact[k]:.6f} | "
                     f"{format_value(float(coupling.max_stable_step[k]))} |")
    lines += ["", f"Verdict: {coupling.verdict}.", "",
              "Cross-check against the FMUs (replayed with the logged inputs to the middle "
              "of the run, state saved, each input perturbed over one step with the state "
              "restored, `walkassist.analysis.fmu_check`):", ""]
    for component, check in details.get("fmu", {}).items():
        if check is None:
            lines.append(f"- {component}: not checked (no plain model, FMU file not found, "
                         "or the FMU cannot save and restore its state)")
        elif isinstance(check, str):
            lines.append(f"- {component}: the FMU could not be replayed: {check}")
        else:
            lines.append(f"- {component} (`{os.path.basename(check.fmu_path)}`, t = "
                         f"{check.time:.2f} s): replay error {check.replay_error:.2g}, "
                         f"one-step input sensitivity d y/d u of the FMU vs the model "
                         f"{check.max_rel_difference:.2g} (relative): "
                         f"{'agree' if check.ok else '**disagree**'}")
    lines.append("")
    return lines


_SAFETY = ["n_let_go", "let_go_all_rest", "let_go_time_to_rest_max",
           "let_go_distance_to_rest_max", "let_go_distance_max", "let_go_speed_rise_max",
           "let_go_speed_after_rest_max", "let_go_creep_speed_max", "energy_injected_unpushed", "v_max", "speed_max",
           "speed_over_limit_max", "time_over_limit", "deceleration_max", "safety_recorded",
           *(f"time_in_safety_{name}" for name in SAFETY_STATE_NAMES.values())]


def _safety_section(run: Run, metrics: dict, others: Sequence[dict],
                    names: Sequence[str]) -> list[str]:
    """The safety case (``walkassist.analysis.safety``): each let-go, then the measures."""
    lines = ["## Safety", "",
             "A let-go: the push on the walker drops to 0.5 N or below (or the human's grip "
             "opens); at rest: |v| < 0.05 m/s (`walkassist.analysis.safety`).", ""]
    episodes = let_gos(run)
    if episodes:
        lines += ["| let-go at [s] | until [s] | speed then [m/s] | time to rest [s] | "
                  "distance to rest [m] | distance [m] | speed-up [m/s] | "
                  "speed once at rest [m/s] | creep [m/s] |", "|---|---|---|---|---|---|---|---|---|"]
        for e in episodes:
            cells = [e.time, e.end, e.speed, e.time_to_rest, e.distance_to_rest, e.distance,
                     e.speed_rise, e.speed_after_rest, e.creep_speed]
            lines.append("| " + " | ".join(format_value(float(c)) for c in cells) + " |")
    else:
        lines.append("No let-go in this run.")
    if not metrics.get("safety_recorded"):
        lines += ["", "The controller of this recording has no `safety` output: the time "
                  "in each safety state is unknown."]
    lines += [""]
    lines += _metrics_table(metrics, _SAFETY, others, names)
    lines.append("")
    return lines


def _tf_text(tf) -> str:
    num = np.atleast_1d(np.squeeze(tf.num[0][0]))
    den = np.atleast_1d(np.squeeze(tf.den[0][0]))

    def poly(c):
        n = len(c) - 1
        terms = []
        for i, a in enumerate(c):
            p = n - i
            if abs(a) < 1e-12:
                continue
            terms.append(f"{a:.4g}" + ("" if p == 0 else (" s" if p == 1 else f" s^{p}")))
        return " + ".join(terms) or "0"

    return f"({poly(num)}) / ({poly(den)})"


_HEADLINE = ["reached_goal", "time_to_goal", "final_position_error", "final_heading_error",
             "passive_time_fraction", "time_in_passive", "time_in_passive_free_heading",
             "time_in_active", "time_in_fallback", "distance_in_passive",
             "distance_in_passive_free_heading", "distance_in_active", "distance_in_fallback",
             "path_length", "energy_dissipated", "energy_injected", "tau_max", "tau_peak_r",
             "tau_peak_l", "tau_peak_ratio", "time_at_torque_limit", "speed_error_rms",
             "speed_error_max", "F_mean", "F_std", "F_min", "F_max", "n_replans",
             "replan_latency_median", "replan_latency_p95", "replan_latency_max",
             "n_infeasible_replans", "n_fallback_replans", "duration", "step_size"]


def analyze(run_path: str | os.PathLike | Run, out_dir: str | os.PathLike, *,
            compare: Sequence[str | os.PathLike | Run] = ()) -> Report:
    """Analyse a run and write ``report.md``, PNGs and ``metrics.json`` into ``out_dir``.

    Parameters
    ----------
    run_path : path-like or Run
        The run's MCAP file (or the run, already loaded).
    out_dir : path-like
        Created if missing.
    compare : sequence of path-like or Run, optional
        Further runs: overlaid on the path figure and tabled beside this run.

    Raises
    ------
    RecordingError
        A file is missing, not MCAP, or not a walkassist recording.
    """
    run = run_path if isinstance(run_path, Run) else load_walk_assist_run(run_path)
    others = [p if isinstance(p, Run) else load_walk_assist_run(p) for p in compare]
    out_dir = os.fspath(out_dir)
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as err:
        raise RecordingError(f"cannot create the output folder ({err.strerror})",
                             path=out_dir) from err
    metrics = compute_metrics(run)
    metrics.update(safety_metrics(run))
    flat, details = stability_summary(run)
    metrics.update(flat)
    other_metrics = [{**compute_metrics(o), **safety_metrics(o)} for o in others]
    figs = {
        "path": figures.plot_path(run, os.path.join(out_dir, "path.png")),
        "states": figures.plot_states(run, os.path.join(out_dir, "states.png")),
        "inputs": figures.plot_inputs(run, os.path.join(out_dir, "inputs.png")),
        "poles": figures.plot_poles(details["plant"], os.path.join(out_dir, "poles.png")),
    }
    names = [figures.run_label(o) for o in others]
    if others:
        figs["compare"] = figures.plot_path([run, *others],
                                            os.path.join(out_dir, "compare_path.png"))
    title = figures.run_label(run)
    lines = [f"# Analysis of `{title}`", "",
             f"Recording: `{os.path.abspath(run.path)}`"
             + (" (**truncated**: the file ends inside a record)" if run.truncated else ""),
             ""]
    verdict = ("reached the goal" if metrics["reached_goal"] else "did **not** reach the goal")
    lines += [f"The walker {verdict}"
              + (f" after {metrics['time_to_goal']:.2f} s" if metrics["reached_goal"] else "")
              + f", {metrics['final_position_error']:.3g} m and "
              f"{metrics['final_heading_error']:.3g} rad from it; "
              f"{100 * metrics['passive_time_fraction']:.0f} % of the time before the goal "
              f"was passive; the motors dissipated {metrics['energy_dissipated']:.3g} J and "
              f"injected {metrics['energy_injected']:.3g} J.", ""]
    lines += ["## Figures", "",
              "Path over the slope's contours, coloured by controller mode:", "",
              "![path](path.png)", "",
              "States against time (non-passive modes shaded):", "", "![states](states.png)",
              "", "Gains, torques and forces:", "", "![inputs](inputs.png)", "",
              "Speed poles of the linearised walker:", "", "![poles](poles.png)", ""]
    if others:
        lines += ["Runs overlaid:", "", "![compare](compare_path.png)", ""]
    lines += ["## Metrics", ""]
    lines += _metrics_table(metrics, _HEADLINE, other_metrics, names)
    lines += [""]
    lines += _safety_section(run, metrics, other_metrics, names)
    lines += _stability_section(details)
    report = os.path.join(out_dir, "report.md")
    with open(report, "w") as f:
        f.write("\n".join(lines) + "\n")
    payload = {"run": os.path.abspath(run.path), "metrics": metrics,
               "compare": {os.path.abspath(o.path): m for o, m in zip(others, other_metrics)}}
    metrics_json = os.path.join(out_dir, "metrics.json")
    with open(metrics_json, "w") as f:
        json.dump(json_ready(payload), f, indent=2, sort_keys=True)
    return Report(out_dir=out_dir, report=report, metrics_json=metrics_json, figures=figs,
                  metrics=metrics)
