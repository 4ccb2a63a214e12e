"""``walkassist analyze RUN.mcap [--out DIR] [--compare OTHER.mcap ...]``.

Writes ``report.md``, the PNG figures and ``metrics.json`` into ``DIR`` (default: the
run's file name without ``.mcap`` plus ``-report``, next to it) and prints where the
report is. Bad input (a missing file, a file that is not MCAP, an MCAP without the
walkassist channels) is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import os

from .metrics import load_walk_assist_run

__all__ = ["add_arguments", "main", "default_out_dir"]


def default_out_dir(run_path: str) -> str:
    """``runs/demo.mcap`` -> ``runs/demo-report``."""
    stem, ext = os.path.splitext(run_path)
    return (stem if ext.lower() == ".mcap" else run_path) + "-report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", metavar="RUN.mcap", help="the recorded run")
    parser.add_argument("-o", "--out", metavar="DIR", default=None,
                        help="output folder (default: RUN-report next to the run)")
    parser.add_argument("--compare", metavar="OTHER.mcap", nargs="+", action="extend",
                        default=[], help="further runs to overlay and table beside it")


def main(args: argparse.Namespace) -> int:
    # Read the inputs first: bad input fails fast, before the plotting stack is imported.
    run = load_walk_assist_run(args.run)
    others = [load_walk_assist_run(p) for p in args.compare]
    from .report import analyze

    out = args.out or default_out_dir(args.run)
    report = analyze(run, out, compare=others)
    m = report.metrics
    print(f"report: {report.report}")
    print(f"metrics: {report.metrics_json}")
    print(f"reached goal: {'yes' if m['reached_goal'] else 'no'}; final position error "
          f"{m['final_position_error']:.3g} m; passive {100 * m['passive_time_fraction']:.0f} %"
          f"; coupling: {'stable' if m['stability_coupling_ok'] else 'UNSTABLE'}")
    to_rest = ("" if not m["n_let_go"] else
               f"longest to rest {m['let_go_time_to_rest_max']:.3g} s; " if m["let_go_all_rest"]
               else "not at rest after every one; ")
    print(f"safety: {m['n_let_go']} let-go(s), {to_rest}"
          + f"{m['energy_injected_unpushed']:.3g} J injected with nobody pushing; "
          f"{m['time_over_limit']:.3g} s over v_max (by up to "
          f"{m['speed_over_limit_max']:.3g} m/s); largest deceleration "
          f"{m['deceleration_max']:.3g} m/s^2")
    return 0
