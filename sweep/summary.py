"""Summary figures of a parameter study (``walkassist analyze-study DIR``).

Reads what ``walkassist sweep`` wrote into DIR (:mod:`walkassist.sweep.study`): the table
``results.csv``, ``study.json`` (the axis columns) and the runs' recordings
``runs/<name>.mcap``. Writes into ``DIR/figures/`` (or ``--out``):

- ``<metric>.png`` for the goal error, the passive share of the time and the injected
  energy: the metric against each axis of the study, one panel per axis, one marker per
  run, coloured by the study's first other axis;
- ``paths.png``: every successful run's path in the plane, overlaid, coloured by the
  first axis;
- ``summary.md``: runs done and failed, the failures with their errors, and per axis
  value the mean of each metric.

The paths are read from the ``/walker`` channel of each recording (JSON messages with
``x`` and ``y``, see ``docs/architecture.md``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from ..errors import ConfigurationError, RecordingError

__all__ = ["SUMMARY_METRICS", "StudyTable", "read_results", "read_path",
           "analyze_study", "add_arguments", "main"]

#: (column, axis label) of the metrics drawn against each axis.
SUMMARY_METRICS: tuple[tuple[str, str], ...] = (
    ("final_position_error", "goal position error [m]"),
    ("passive_time_fraction", "passive share of the time [1]"),
    ("energy_injected", "energy injected by the motors [J]"),
)


@dataclass(frozen=True)
class StudyTable:
    """The results table of a study.

    Attributes
    ----------
    rows : list of dict
        One per run, values parsed (numbers as float, empty cells as None).
    axes : tuple of str
        The columns that are axes of the study (in axis order).
    """

    rows: list[dict[str, Any]]
    axes: tuple[str, ...]

    def ok(self) -> list[dict[str, Any]]:
        """The rows of the runs that succeeded."""
        return [r for r in self.rows if r.get("status") == "ok"]


def _parse(cell: str) -> Any:
    if cell == "":
        return None
    try:
        return float(cell)
    except ValueError:
        return cell


def read_results(study_dir: str | os.PathLike) -> StudyTable:
    """Read ``results.csv`` of a study folder and find its axis columns.

    Raises
    ------
    ConfigurationError
        DIR has no ``results.csv``.
    """
    study_dir = Path(study_dir)
    path = study_dir / "results.csv"
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            columns = list(reader.fieldnames or ())
            rows = [{k: _parse(v) for k, v in row.items()} for row in reader]
    except FileNotFoundError as err:
        raise ConfigurationError("not a study folder (no results.csv); run "
                                 "'walkassist sweep' first", path=str(study_dir)) from err
    if not {"run", "status"} <= set(columns):
        raise ConfigurationError("results.csv lacks the run and status columns",
                                 path=str(path))
    axes = _axis_columns(study_dir, columns)
    return StudyTable(rows, axes)


def _axis_columns(study_dir: Path, columns: Sequence[str]) -> tuple[str, ...]:
    """Axis columns: from ``study.json`` (written by the sweep), else every column
    named like ``comp.var``."""
    try:
        names = json.loads((study_dir / "study.json").read_text(encoding="utf-8"))["axes"]
    except (OSError, ValueError, KeyError, TypeError):
        names = [c for c in columns if "." in c]
    return tuple(n for n in names if n in columns)


def read_path(mcap_path: str | os.PathLike) -> tuple[list[float], list[float]]:
    """The walker's path (x, y) [m] from a recording's ``/walker`` channel.

    Raises
    ------
    RecordingError
        The file is missing, not MCAP, or has no ``/walker`` messages with x and y.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    xs: list[float] = []
    ys: list[float] = []
    try:
        with open(mcap_path, "rb") as f:
            reader = make_reader(f)
            for _schema, _channel, message in reader.iter_messages(topics=["/walker"]):
                data = json.loads(message.data)
                xs.append(float(data["x"]))
                ys.append(float(data["y"]))
    except FileNotFoundError as err:
        raise RecordingError("recording not found", path=str(mcap_path)) from err
    except (McapError, ValueError, KeyError, TypeError, EOFError) as err:
        raise RecordingError(f"cannot read the walker's path: {err}",
                             path=str(mcap_path)) from err
    if not xs:
        raise RecordingError("no /walker messages", path=str(mcap_path))
    return xs, ys


def _is_number(v: Any) -> bool:
    return isinstance(v, float) and math.isfinite(v)


def _axis_values(rows, axis) -> list:
    values = []
    for r in rows:
        v = r.get(axis)
        if v is not None and v not in values:
            values.append(v)
    numeric = all(_is_number(v) for v in values)
    return sorted(values) if numeric else sorted(values, key=str)


def _plot_metric(table: StudyTable, metric: str, label: str, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in table.ok() if _is_number(r.get(metric))]
    if not rows or not table.axes:
        return None
    n = len(table.axes)
    fig, axs = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False, sharey=True)
    for ax, axis in zip(axs[0], table.axes):
        colour_by = next((a for a in table.axes if a != axis), None)
        groups = _axis_values(rows, colour_by) if colour_by else [None]
        values = _axis_values(rows, axis)
        numeric = all(_is_number(v) for v in values)
        for i, g in enumerate(groups):
            sel = [r for r in rows if colour_by is None or r.get(colour_by) == g]
            xs = [r[axis] if numeric else values.index(r[axis]) for r in sel
                  if r.get(axis) is not None]
            ys = [r[metric] for r in sel if r.get(axis) is not None]
            ax.plot(xs, ys, "o", color=plt.cm.viridis(i / max(len(groups) - 1, 1)),
                    alpha=0.8, label=None if g is None else f"{colour_by} = {g:g}"
                    if _is_number(g) else f"{colour_by} = {g}")
        if not numeric:
            ax.set_xticks(range(len(values)), [str(v) for v in values])
            ax.set_xlim(-0.5, len(values) - 0.5)
        ax.set_xlabel(axis)
        ax.grid(True, alpha=0.3)
        if colour_by is not None and len(groups) <= 8:
            ax.legend(fontsize="small")
    axs[0][0].set_ylabel(label)
    fig.suptitle(f"{label} against each axis ({len(rows)} runs)")
    fig.tight_layout()
    path = out / f"{metric}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_paths(table: StudyTable, study_dir: Path, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in table.ok() if r.get("mcap")]
    axis = table.axes[0] if table.axes else None
    values = _axis_values(rows, axis) if axis else [None]
    fig, ax = plt.subplots(figsize=(6.0, 6.0))
    drawn = 0
    labelled = set()
    starts: set[tuple[float, float]] = set()
    for r in rows:
        mcap = Path(str(r["mcap"]))
        if not mcap.is_file():  # the folder was moved: look next to results.csv
            mcap = study_dir / "runs" / mcap.name
        try:
            xs, ys = read_path(mcap)
        except RecordingError:
            continue
        v = r.get(axis) if axis else None
        i = values.index(v) if v in values else 0
        label = None
        if axis and v not in labelled and len(values) <= 10:
            labelled.add(v)
            label = f"{axis} = {v:g}" if _is_number(v) else f"{axis} = {v}"
        ax.plot(xs, ys, color=plt.cm.viridis(i / max(len(values) - 1, 1)), lw=1.0,
                alpha=0.7, label=label)
        starts.add((xs[0], ys[0]))
        drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    goals = {(r["goal_x"], r["goal_y"]) for r in rows
             if _is_number(r.get("goal_x")) and _is_number(r.get("goal_y"))}
    for i, (sx, sy) in enumerate(sorted(starts)):
        ax.plot(sx, sy, "ko", ms=6, label="start" if i == 0 else None)
    for i, (gx, gy) in enumerate(sorted(goals)):
        ax.plot(gx, gy, "r*", ms=12, label="goal" if i == 0 else None)
        labelled.add("goal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    if labelled:
        ax.legend(fontsize="small")
    ax.set_title(f"Paths of {drawn} runs")
    fig.tight_layout()
    path = out / "paths.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _summary(table: StudyTable, figures: list[Path]) -> str:
    ok = table.ok()
    failed = [r for r in table.rows if r.get("status") != "ok"]
    lines = ["# Study summary", "",
             f"{len(table.rows)} runs: {len(ok)} ok, {len(failed)} failed.", ""]
    if failed:
        lines += ["## Failed runs", "", "| run | " + " | ".join(table.axes) + " | error |",
                  "|---" * (len(table.axes) + 2) + "|"]
        for r in failed:
            cells = ["" if r.get(a) is None else str(r.get(a)) for a in table.axes]
            error = str(r.get("error") or "").replace("|", "\\|")
            lines.append(f"| {r['run']} | " + " | ".join(cells) + f" | {error} |")
        lines.append("")
    for axis in table.axes:
        lines += [f"## Against {axis}", "",
                  f"| {axis} | runs | " + " | ".join(m for m, _ in SUMMARY_METRICS) + " |",
                  "|---" * (len(SUMMARY_METRICS) + 2) + "|"]
        for v in _axis_values(ok, axis):
            sel = [r for r in ok if r.get(axis) == v]
            means = []
            for metric, _ in SUMMARY_METRICS:
                nums = [r[metric] for r in sel if _is_number(r.get(metric))]
                means.append(f"{sum(nums) / len(nums):.4g}" if nums else "")
            lines.append(f"| {v} | {len(sel)} | " + " | ".join(means) + " |")
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures] + [""]
    return "\n".join(lines)


def analyze_study(study_dir: str | os.PathLike, *, out: str | os.PathLike | None = None
                  ) -> list[Path]:
    """Write the summary figures and ``summary.md`` of a study.

    Parameters
    ----------
    study_dir : path-like
        The ``--out`` folder of ``walkassist sweep``.
    out : path-like, optional
        Where to write; default ``study_dir/figures``.

    Returns
    -------
    list of Path
        The files written (PNGs, then ``summary.md``).
    """
    study_dir = Path(study_dir)
    table = read_results(study_dir)
    out = Path(out) if out is not None else study_dir / "figures"
    out.mkdir(parents=True, exist_ok=True)
    figures = [p for p in (_plot_metric(table, m, label, out) for m, label in SUMMARY_METRICS)
               if p is not None]
    paths = _plot_paths(table, study_dir, out)
    if paths is not None:
        figures.append(paths)
    summary = out / "summary.md"
    summary.write_text(_summary(table, figures), encoding="utf-8")
    return figures + [summary]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``walkassist analyze-study``."""
    parser.add_argument("study_dir", metavar="DIR", help="output folder of 'walkassist sweep'")
    parser.add_argument("-o", "--out", metavar="DIR", help="where to write (default DIR/figures)")


def main(args: argparse.Namespace) -> int:
    """``walkassist analyze-study``."""
    for path in analyze_study(args.study_dir, out=args.out):
        print(path)
    return 0
