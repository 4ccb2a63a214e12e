"""docs/examples/: the notebook-style examples run as scripts on real recordings."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fmu_support import fmu_paths  # noqa: F401 (fixture)
from needs import require_module
from walkassist import cli
from walkassist.recording.reader import load_run

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"


def test_compare_runs(tmp_path, fmu_paths):  # noqa: F811
    require_module("pandas", "by the example: the pandas extra (test extra)")
    fmu_dir = next(iter(fmu_paths.values())).parent
    paths = []
    for scenario in ("paper-flat-10", "paper-flat-16"):
        paths.append(tmp_path / f"{scenario}.mcap")
        assert cli.main(["run", "--scenario", scenario, "--fmu-dir", str(fmu_dir), "-o",
                         str(paths[-1]), "--no-progress", "--json"]) == 0
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(EXAMPLES / "compare_runs.py"), *map(str, paths)],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    figure = tmp_path / "compare_runs.png"
    assert figure.stat().st_size > 10_000 and f"figure: {figure}" in proc.stdout
    lines = {line.split(":")[0]: line for line in proc.stdout.splitlines()}
    for path in paths:
        run = load_run(path)
        end = run.time("walker")[-1]
        assert f"end {end:.2f} s" in lines[run.scenario]
        assert f"braked {run['walker.E_dissipated'][-1]:.1f} J" in lines[run.scenario]
