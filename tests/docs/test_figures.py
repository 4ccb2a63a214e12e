"""tools/docs_figures.py: the figures the README and docs quote are those of a fresh run
(the portable numerics profile makes them the same on every x86-64 machine), to their
printed precision. After a change that moves them: `make docs-figures`."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fmu_support import fmu_paths  # noqa: F401 (fixture)

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools"))

import docs_figures  # noqa: E402


def test_every_marker_is_closed_and_named():
    for path in docs_figures.DOCS:
        text = path.read_text()
        assert text.count("<!--fig:") == text.count("<!--/fig-->") == \
            len(docs_figures.MARKER.findall(text)), path.name
    names = [n for found in docs_figures.quoted().values() for n, _ in found]
    assert {"demo.goal", "force-sensor.by-noise", "paper.band"} <= set(names)


def test_a_figure_that_moved_is_reported():
    found = dict(n for f in docs_figures.quoted().values() for n in f)
    moved = {**found, "demo.goal": "9.9 mm and 9.9 deg off"}
    problems = docs_figures.compare(moved)
    assert problems == [f"README.md: demo.goal: the docs say {found['demo.goal']!r}, a fresh "
                        "run '9.9 mm and 9.9 deg off'"]
    assert docs_figures.compare(found) == []


@pytest.mark.slow
@pytest.mark.skipif(os.uname().machine != "x86_64",
                    reason="the figures were made on x86-64; aarch64 differs in the last bits")
def test_the_quoted_figures_are_those_of_a_fresh_run(fmu_paths):  # noqa: F811
    fmu_dir = next(iter(fmu_paths.values())).parent
    done = subprocess.run([sys.executable, str(REPO / "tools" / "docs_figures.py"), "--check",
                           "--fmu-dir", str(fmu_dir)], capture_output=True, text=True,
                          timeout=1200)
    problems = [line for line in done.stderr.splitlines() if line.startswith("docs-figures:")]
    assert done.returncode == 0 and problems == [], "\n".join(problems)
    assert done.stdout.strip().endswith("figures, as the docs quote them")
