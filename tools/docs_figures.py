"""The results the README and docs quote, from fresh runs (``make docs-figures``).

A quoted figure sits between markers in the Markdown, ``<!--fig:NAME-->text<!--/fig-->``
(invisible where the Markdown is rendered); this script computes every figure from new
runs under the portable numerics profile (walkassist/blas.py) and

- with ``--write`` puts the new text between the markers, and the two pictures that go
  with them, ``docs/figures/demo-path.png`` and ``force-sensor-position-error.png``, in
  place (``make docs-figures``);
- with ``--check`` (the default; ``tests/docs/test_figures.py``) compares the text in the
  docs with the fresh one, to the printed precision, and lists the figures that differ
  (exit 1), that the docs name but nothing computes, or that are computed but quoted
  nowhere.

The figures (:func:`figures`):

- ``demo.*``: ``paper-flat-16`` (the README's demo run): goal error and the modes;
- ``force-sensor.*``: the study ``studies/force-sensor.toml`` (docs/scenarios.md): the
  two tables of goal error, speed error, passive fraction and heading error;
- ``paper.*``: the paper's four scenarios with and without the speed band of
  ``make paper`` (README and docs/analysis.md): goal errors, active time, speed errors.

Usage: ``python tools/docs_figures.py [--check | --write] [--fmu-dir DIR] [--workers N]``
(about a minute on two cores: 28 runs of the study, 9 single runs).
"""

from __future__ import annotations

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

import argparse  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402
from statistics import mean  # noqa: E402

import shutil  # noqa: E402

from walkassist.analysis.metrics import compute_metrics  # noqa: E402
from walkassist.analysis.report import analyze  # noqa: E402
from walkassist.app import run_scenario  # noqa: E402
from walkassist.app.visualisation import walk_assist_logger  # noqa: E402
from walkassist.recording import load_run  # noqa: E402
from walkassist.sweep.study import read_study, run_study  # noqa: E402
from walkassist.sweep.summary import analyze_study  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
#: The Markdown files whose figures are kept.
DOCS = (REPO / "README.md", *sorted((REPO / "docs").glob("*.md")))
PICTURES = REPO / "docs" / "figures"
MARKER = re.compile(r"<!--fig:([\w.-]+)-->(.*?)<!--/fig-->", re.S)
PAPER = ("paper-flat-6", "paper-flat-10", "paper-flat-16", "paper-slope-16")
SPEED_BAND = "controller.speed_band=0.02"  # as the Makefile's `make paper`


def _recorded(name: str, fmu_dir: str, tmp: Path, parameters=()) -> Path:
    path = tmp / f"{name}-{len(parameters)}.mcap"
    run_scenario(name, fmu_dir=fmu_dir, parameters=list(parameters),
                 observers=[walk_assist_logger(path, command_line=["docs-figures"])])
    return path


def _metrics(name: str, fmu_dir: str, tmp: Path, parameters=()) -> dict:
    return compute_metrics(load_run(_recorded(name, fmu_dir, tmp, parameters)))


def _modes(m: dict) -> str:
    if m["time_in_active"] == 0.0 and m.get("time_in_fallback", 0.0) == 0.0:
        return "passive (braking only) the whole way"
    return f"passive {m['passive_time_fraction'] * 100:.0f} % of the time"


def demo(fmu_dir: str, tmp: Path, *, pictures: bool = False) -> dict[str, str]:
    path = _recorded("paper-flat-16", fmu_dir, tmp)
    m = compute_metrics(load_run(path))
    if pictures:  # the README's picture is make demo's path.png
        analyze(load_run(path), tmp / "demo-report")
        shutil.copyfile(tmp / "demo-report" / "path.png", PICTURES / "demo-path.png")
    return {"demo.goal": f"{m['final_position_error'] * 1e3:.1f} mm and "
                         f"{abs(math.degrees(m['final_heading_error'])):.1f} deg off",
            "demo.modes": _modes(m)}


def _row(label: str, values) -> str:
    return f"| {label} | " + " | ".join(values) + " |"


def force_sensor(fmu_dir: str, tmp: Path, workers: int, *,
                 pictures: bool = False) -> dict[str, str]:
    study = replace(read_study(REPO / "studies" / "force-sensor.toml"), fmu_dir=fmu_dir)
    rows = [r for r in run_study(study, tmp / "force-sensor", workers=workers,
                                 progress=False).rows]
    if pictures:  # docs/scenarios.md's picture is analyze-study's goal error
        analyze_study(tmp / "force-sensor", out=tmp / "force-sensor-figures")
        shutil.copyfile(tmp / "force-sensor-figures" / "final_position_error.png",
                        PICTURES / "force-sensor-position-error.png")
    failed = [r["run"] for r in rows if r["status"] != "ok"]
    if failed:
        raise SystemExit(f"docs-figures: force-sensor: runs failed: {', '.join(failed)}")
    delays = sorted({r["force-sensor.delay"] for r in rows})
    noises = sorted({r["force-sensor.std"] for r in rows})

    def at(delay=None, std=None):
        return [r for r in rows if (delay is None or r["force-sensor.delay"] == delay)
                and (std is None or r["force-sensor.std"] == std)]

    by_delay = "\n".join([
        _row("delay [s]", [f"{d:g}" for d in delays]),
        "|---" * (len(delays) + 1) + "|",
        _row("goal position error [mm]",
             [f"{mean(r['final_position_error'] for r in at(delay=d)) * 1e3:.2f}"
              for d in delays]),
        _row("speed error rms [mm/s], no noise",
             [f"{at(delay=d, std=0.0)[0]['speed_error_rms'] * 1e3:.1f}" for d in delays])])
    by_noise = "\n".join([
        _row("noise std [N]", [f"{s:g}" for s in noises]),
        "|---" * (len(noises) + 1) + "|",
        _row("goal position error [mm]",
             [f"{mean(r['final_position_error'] for r in at(std=s)) * 1e3:.2f}"
              for s in noises]),
        _row("passive time fraction",
             [f"{mean(r['passive_time_fraction'] for r in at(std=s)):.3f}" for s in noises]),
        _row("fallback re-plans (all delays)",
             [f"{sum(int(r['n_fallback_replans']) for r in at(std=s))}" for s in noises]),
        _row("heading error [mrad], no delay",
             [f"{at(delay=0.0, std=s)[0]['final_heading_error'] * 1e3:+.2f}" for s in noises])])
    errors = [r["final_position_error"] * 1e3 for r in rows]
    reached = sum(bool(r["reached_goal"]) for r in rows)
    return {"force-sensor.by-delay": f"\n{by_delay}\n", "force-sensor.by-noise": f"\n{by_noise}\n",
            "force-sensor.runs": f"{len(rows)} runs",
            "force-sensor.reached": f"{reached} of {len(rows)} runs reached the goal",
            "force-sensor.error-range": f"{min(errors):.1f}-{max(errors):.1f} mm",
            "force-sensor.durations": (f"{min(r['duration'] for r in rows):.2f}-"
                                       f"{max(r['duration'] for r in rows):.2f} s"),
            "force-sensor.energy": (
                "No energy was injected in any run" if max(r["energy_injected"] for r in rows)
                == 0.0 else f"At most {max(r['energy_injected'] for r in rows):.2f} J was "
                            "injected")}


def paper(fmu_dir: str, tmp: Path) -> dict[str, str]:
    plain = [_metrics(s, fmu_dir, tmp) for s in PAPER]
    band = [_metrics(s, fmu_dir, tmp, [SPEED_BAND]) for s in PAPER]
    both = plain + band
    active = {m["time_in_active"] for m in both}
    speed = [m["speed_error_max"] for m in band]
    return {
        "paper.goal": (f"{max(m['final_position_error'] for m in plain) * 1e3:.1f} mm and "
                       f"{max(abs(math.degrees(m['final_heading_error'])) for m in plain):.2f}"
                       " deg"),
        "paper.active": ("finds a passive plan at every re-plan" if active == {0.0} else
                         f"is in the active mode for {min(active):.2f}-{max(active):.2f} s"),
        "paper.band-speed": f"{max(speed):.3f} m/s",
        "paper.band": (f"{'0 s' if active == {0.0} else 'some active time'} for all four "
                       f"with either, largest |v - 1| {min(speed):.3f}-{max(speed):.3f} m/s, "
                       f"all at the goal within "
                       f"{max(m['final_position_error'] for m in both) * 1e3:.1f} mm"),
    }


def figures(fmu_dir: str, *, workers: int = 2, pictures: bool = False) -> dict[str, str]:
    """Every figure of the docs, by name, as the docs print it (``pictures``: also write
    the docs' pictures of the same runs)."""
    with tempfile.TemporaryDirectory(prefix="walkassist-docs-figures-") as tmp:
        tmp = Path(tmp)
        return {**demo(fmu_dir, tmp, pictures=pictures),
                **force_sensor(fmu_dir, tmp, workers, pictures=pictures),
                **paper(fmu_dir, tmp)}


def quoted() -> dict[Path, list[tuple[str, str]]]:
    """The figures in the docs: file -> [(name, text)]."""
    return {path: MARKER.findall(path.read_text()) for path in DOCS if "<!--fig:" in
            path.read_text()}


def compare(fresh: dict[str, str]) -> list[str]:
    """What differs between the docs and ``fresh``, one line each (empty: all agree)."""
    problems = []
    named = set()
    for path, found in quoted().items():
        for name, text in found:
            named.add(name)
            rel = path.relative_to(REPO)
            if name not in fresh:
                problems.append(f"{rel}: {name}: no such figure")
            elif text != fresh[name]:
                problems.append(f"{rel}: {name}: the docs say {text!r}, a fresh run "
                                f"{fresh[name]!r}")
    problems += [f"{name}: computed but quoted nowhere" for name in sorted(set(fresh) - named)]
    return problems


def write(fresh: dict[str, str]) -> list[Path]:
    """Put ``fresh`` between the markers; the files changed."""
    changed = []
    for path in quoted():
        text = path.read_text()
        new = MARKER.sub(lambda m: f"<!--fig:{m.group(1)}-->"
                                   f"{fresh.get(m.group(1), m.group(2))}<!--/fig-->", text)
        if new != text:
            path.write_text(new)
            changed.append(path)
    return changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="compare (the default)")
    mode.add_argument("--write", action="store_true", help="write the fresh figures")
    parser.add_argument("--fmu-dir", default=str(REPO / "build" / "fmus"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    fresh = figures(args.fmu_dir, workers=args.workers, pictures=args.write)
    if args.write:
        for path in write(fresh):
            print(f"docs-figures: wrote {path.relative_to(REPO)}")
    problems = compare(fresh)
    for line in problems:
        print(f"docs-figures: {line}", file=sys.stderr)
    if not problems:
        print(f"docs-figures: {len(fresh)} figures, as the docs quote them")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
