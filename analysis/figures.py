"""The paper's figures from recorded runs (matplotlib, Agg backend, PNG).

- :func:`plot_path` -- the path in the plane over the slope's contours, coloured by
  controller mode, with start and goal (paper Fig. 4, 8); several runs overlaid
  (Fig. 7).
- :func:`plot_states` -- x, y, theta, v, omega against time (Fig. 5, 9).
- :func:`plot_inputs` -- K_r, K_l, tau_r, tau_l, F, F_g against time (Fig. 6, 10).
- :func:`plot_poles` -- the walker's speed poles along the run (stability check 1).

Every function writes one PNG and returns its path. Time axes are shaded by
controller mode so the figures read against the metrics table.
"""

from __future__ import annotations

import math
import os
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from .metrics import MODE_NAMES  # noqa: E402
from ..recording.reader import Run  # noqa: E402
from .stability import walker_slope  # noqa: E402

__all__ = ["MODE_COLORS", "run_label", "plot_path", "plot_states", "plot_inputs",
           "plot_poles"]

#: Colour of each controller mode.
MODE_COLORS = {0: "tab:green", 1: "tab:cyan", 2: "tab:red", 3: "tab:orange", 4: "0.45",
               -1: "0.6"}
_MODE_LABELS = {0: "passive", 1: "passive, free heading", 2: "active", 3: "fallback",
                4: "done", -1: "unknown"}
_RUN_COLORS = ("tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
_DPI = 110


def _walker_modes(run: Run) -> np.ndarray:
    t = run.time("walker")
    if "controller.mode" not in run:
        return np.full(t.shape, -1, dtype=int)
    mode = run.at("controller.mode", t)
    return np.where(np.isfinite(mode), np.round(mode), -1).astype(int)


def run_label(run: Run) -> str:
    """The run's scenario name, else its file name without extension."""
    return run.scenario or os.path.splitext(os.path.basename(run.path))[0]


def _slope_background(ax, runs: Sequence[Run], xlim, ylim) -> None:
    slope = walker_slope(runs[0])
    ys = np.linspace(ylim[0], ylim[1], 200)
    z = np.asarray(slope.derivatives(ys)[0], dtype=float) * np.ones_like(ys)
    if np.ptp(z) < 1e-9:
        return False
    xs = np.linspace(xlim[0], xlim[1], 2)
    Z = np.tile(z[:, None], (1, xs.size))
    cf = ax.contourf(xs, ys, Z, levels=12, cmap="Greys", alpha=0.35)
    ax.contour(xs, ys, Z, levels=6, colors="0.4", linewidths=0.6)
    cbar = ax.figure.colorbar(cf, ax=ax, shrink=0.8, pad=0.02)
    cbar.set_label("slope height z [m]")
    return True


def _goal(run: Run):
    gx, gy = run.first("controller.goal_x"), run.first("controller.goal_y")
    gt = run.first("controller.goal_theta")
    return gx, gy, gt


def plot_path(runs: Run | Sequence[Run], out: str | os.PathLike, *,
              labels: Sequence[str] | None = None, title: str | None = None) -> str:
    """The walker's path in the (x, y) plane over the slope's contours.

    Parameters
    ----------
    runs : Run or sequence of Run
        One run: the path is coloured by controller mode. Several runs: one colour per
        run, the non-passive stretches drawn over it with the mode colours.
    out : path-like
        The PNG to write.
    labels : sequence of str, optional
        Legend labels of the runs (default: scenario names or file names).
    title : str, optional

    Returns
    -------
    str
        ``out``.
    """
    runs = [runs] if isinstance(runs, Run) else list(runs)
    labels = list(labels) if labels is not None else [run_label(r) for r in runs]
    fig, ax = plt.subplots(figsize=(7.0, 7.4))
    xs = np.concatenate([r["walker.x"] for r in runs])
    ys = np.concatenate([r["walker.y"] for r in runs])
    goals = [_goal(r) for r in runs]
    gx = [g[0] for g in goals if math.isfinite(g[0])]
    gy = [g[1] for g in goals if math.isfinite(g[1])]
    lo_x, hi_x = min(np.min(xs), *gx) if gx else np.min(xs), max(np.max(xs), *gx) if gx else np.max(xs)
    lo_y, hi_y = min(np.min(ys), *gy) if gy else np.min(ys), max(np.max(ys), *gy) if gy else np.max(ys)
    pad = 0.08 * max(hi_x - lo_x, hi_y - lo_y, 1.0)
    xlim, ylim = (lo_x - pad, hi_x + pad), (lo_y - pad, hi_y + pad)
    sloped = _slope_background(ax, runs, xlim, ylim)
    handles = []
    used_modes: set[int] = set()
    for n, (run, label) in enumerate(zip(runs, labels)):
        x, y = run["walker.x"], run["walker.y"]
        mode = _walker_modes(run)
        pts = np.column_stack([x, y])
        segs = np.stack([pts[:-1], pts[1:]], axis=1)
        if len(runs) == 1:
            colors = [MODE_COLORS.get(int(m), "0.6") for m in mode[:-1]]
            ax.add_collection(LineCollection(segs, colors=colors, linewidths=2.6))
            used_modes.update(int(m) for m in mode[:-1])
        else:
            color = _RUN_COLORS[n % len(_RUN_COLORS)]
            ax.plot(x, y, color=color, lw=1.6)
            handles.append(Line2D([], [], color=color, lw=1.6, label=label))
            hot = (mode[:-1] >= 1) & (mode[:-1] <= 3)
            if np.any(hot):
                colors = [MODE_COLORS.get(int(m), "0.6") for m in mode[:-1][hot]]
                ax.add_collection(LineCollection(segs[hot], colors=colors, linewidths=4.0,
                                                 alpha=0.8))
                used_modes.update(int(m) for m in mode[:-1][hot])
        ax.plot(x[-1], y[-1], marker="o", ms=5, color="k")
    # start and goal, with headings
    r0 = runs[0]
    x0, y0, th0 = r0["walker.x"][0], r0["walker.y"][0], r0["walker.theta"][0]
    arrow = 0.06 * max(hi_x - lo_x, hi_y - lo_y, 1.0)
    ax.plot(x0, y0, marker="s", ms=9, color="tab:blue", ls="none", zorder=5)
    ax.annotate("", xy=(x0 + arrow * math.cos(th0), y0 + arrow * math.sin(th0)),
                xytext=(x0, y0), arrowprops=dict(arrowstyle="->", color="tab:blue", lw=1.5))
    handles.append(Line2D([], [], marker="s", ms=8, color="tab:blue", ls="none",
                          label=f"start ({x0:.1f}, {y0:.1f}) m"))
    g = goals[0]
    if math.isfinite(g[0]) and math.isfinite(g[1]):
        ax.plot(g[0], g[1], marker="*", ms=16, color="gold", mec="k", ls="none", zorder=5)
        if math.isfinite(g[2]):
            ax.annotate("", xy=(g[0] + arrow * math.cos(g[2]), g[1] + arrow * math.sin(g[2])),
                        xytext=(g[0], g[1]),
                        arrowprops=dict(arrowstyle="->", color="k", lw=1.5))
        handles.append(Line2D([], [], marker="*", ms=12, color="gold", mec="k", ls="none",
                              label=f"goal ({g[0]:.1f}, {g[1]:.1f}) m"))
    handles.append(Line2D([], [], marker="o", ms=5, color="k", ls="none", label="end of run"))
    for code in sorted(used_modes):
        handles.append(Patch(color=MODE_COLORS.get(code, "0.6"),
                             label=f"mode: {_MODE_LABELS.get(code, code)}"))
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3,
              fontsize=8, framealpha=0.9)
    ax.set_title(title or (("Path of the walker" if len(runs) == 1 else
                            "Paths of the walker, runs overlaid")
                           + ("" if sloped else " (flat ground)")))
    fig.tight_layout()
    fig.savefig(out, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return os.fspath(out)


def _shade_modes(ax, run: Run) -> set[int]:
    t = run.time("walker")
    mode = _walker_modes(run)
    used = set()
    if t.size < 2:
        return used
    starts = np.flatnonzero(np.concatenate([[True], mode[1:] != mode[:-1]]))
    ends = np.concatenate([starts[1:], [t.size - 1]])
    for s, e in zip(starts, ends):
        code = int(mode[s])
        if code in (0, 4):
            continue  # passive is the background; done is the end of the run
        ax.axvspan(t[s], t[e], color=MODE_COLORS.get(code, "0.6"), alpha=0.15, lw=0)
        used.add(code)
    return used


def _time_panels(run: Run, panels, out, title: str) -> str:
    n = len(panels)
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 1.75 * n + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    used: set[int] = set()
    for ax, (ylabel, series) in zip(axes, panels):
        used |= _shade_modes(ax, run)
        for t, values, label, style in series:
            ax.plot(t, values, label=label, **style)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if len(series) > 1:
            ax.legend(loc="best", fontsize=7, ncol=len(series))
    axes[-1].set_xlabel("t [s]")
    if used:
        fig.legend(handles=[Patch(color=MODE_COLORS[c], alpha=0.3,
                                  label=f"mode: {_MODE_LABELS[c]}") for c in sorted(used)],
                   loc="upper right", fontsize=8, ncol=len(used))
    fig.suptitle(title, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(out, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return os.fspath(out)


def _series(run: Run, key: str, label: str | None = None, **style):
    component = key.split(".")[0]
    if key not in run:
        return None
    return (run.time(component), run[key], label or key.split(".")[1], style)


def _unit(run: Run, key: str, fallback: str) -> str:
    # "1" is the logger's placeholder for a unit the FMU does not declare
    unit = run.unit(key)
    return fallback if unit in (None, "", "1") else unit


def plot_states(run: Run, out: str | os.PathLike) -> str:
    """x, y, theta, v and omega against time (paper Fig. 5, 9); goal values dashed."""
    goal = {"x": run.first("controller.goal_x"), "y": run.first("controller.goal_y"),
            "theta": run.first("controller.goal_theta"), "v": run.first("controller.goal_v")}
    panels = []
    for name, unit in (("x", "m"), ("y", "m"), ("theta", "rad"), ("v", "m/s"),
                       ("omega", "rad/s")):
        s = _series(run, f"walker.{name}", name, color="tab:blue", lw=1.4)
        if s is None:
            continue
        series = [s]
        if math.isfinite(goal.get(name, math.nan)):
            t = run.time("walker")
            series.append((t[[0, -1]], [goal[name]] * 2, f"goal {name}",
                           dict(color="k", ls="--", lw=1.0)))
        symbol = {"theta": "\u03b8", "omega": "\u03c9"}.get(name, name)
        panels.append((f"{symbol} [{_unit(run, 'walker.' + name, unit)}]", series))
    return _time_panels(run, panels, out, f"State of the walker: {run_label(run)}")


def plot_inputs(run: Run, out: str | os.PathLike) -> str:
    """K_r, K_l, tau_r, tau_l, F and F_g against time (paper Fig. 6, 10)."""
    panels = []
    gains = [s for s in (_series(run, "walker.K_r", "K_r", color="tab:blue", lw=1.3, drawstyle="steps-pre"),
                         _series(run, "walker.K_l", "K_l", color="tab:red", lw=1.3, drawstyle="steps-pre")) if s]
    if gains:
        panels.append(("gain K [N m s/rad]", gains))
    torques = [s for s in (_series(run, "walker.tau_r", "\u03c4_r", color="tab:blue", lw=1.3),
                           _series(run, "walker.tau_l", "\u03c4_l", color="tab:red", lw=1.3))
               if s]
    tau_max = run.first("walker.tau_max")
    if torques:
        peak = max(float(np.nanmax(np.abs(s[1]))) for s in torques)
        if math.isfinite(tau_max) and peak >= 0.4 * tau_max:
            t = run.time("walker")
            for sign in (1, -1):
                torques.append((t[[0, -1]], [sign * tau_max] * 2,
                                "\u00b1\u03c4_max" if sign > 0 else "_nolegend_",
                                dict(color="k", ls=":", lw=1.0)))
        elif math.isfinite(tau_max):
            torques.append(([], [], f"limit \u00b1{tau_max:g} N m (off scale)",
                            dict(color="k", ls=":", lw=1.0)))
        panels.append(("torque \u03c4 [N m]", torques))
    forces = [s for s in (_series(run, "walker.F", "F (user)", color="tab:green", lw=1.3, drawstyle="steps-pre"),
                          _series(run, "walker.F_g", "F_g (gravity)", color="tab:brown",
                                  lw=1.3)) if s]
    if forces:
        panels.append(("force [N]", forces))
    return _time_panels(run, panels, out, f"Gains, torques and forces: {run_label(run)}")


def plot_poles(result, out: str | os.PathLike, *, title: str = "") -> str:
    """Real parts of the walker's speed poles along the run (stability check 1).

    Parameters
    ----------
    result : PlantStability
    out : path-like
    """
    fig, ax = plt.subplots(figsize=(7.5, 3.4))
    t = result.time
    for k, style in ((0, dict(color="tab:blue")), (1, dict(color="tab:purple"))):
        ax.plot(t, result.speed_poles[:, k].real, lw=1.3,
                label=f"Re \u03bb{k + 1} of (v, \u03c9) block", **style)
    mode = result.mode
    for code in sorted(set(int(m) for m in mode)):
        if code in (1, 2, 3):
            sel = mode == code
            ax.scatter(t[sel], np.max(result.speed_poles[sel].real, axis=1), s=6,
                       color=MODE_COLORS[code], label=f"mode: {_MODE_LABELS[code]}", zorder=3)
    ax.plot(t, result.poles.real.max(axis=1), color="0.5", ls="--", lw=1.0,
            label="max Re of the full Jacobian (x, y, \u03b8, v, \u03c9)")
    ax.axhline(0.0, color="k", lw=0.8)
    span = np.ptp(result.speed_poles.real) if t.size else 0.0
    low = np.min(np.abs(result.speed_poles.real)) if t.size else 0.0
    if t.size and low > 0 and span / low > 100:
        ax.set_yscale("symlog", linthresh=max(low, 1e-3))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("pole real part [1/s]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "Walker linearised along the run: speed poles")
    fig.tight_layout()
    fig.savefig(out, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return os.fspath(out)
