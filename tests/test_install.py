"""The package outside the repository: the wheel, installed into a fresh venv, runs a
scenario from an empty folder (the FMUs built on first use into the user cache)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fmu_support import fmu_paths  # noqa: F401 (fixture)

REPO = Path(__file__).resolve().parents[1]


def _sh(*argv, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in argv], capture_output=True, text=True, **kw)


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_wheel_in_a_fresh_venv_runs_a_scenario_from_an_empty_folder(tmp_path, fmu_paths):  # noqa: F811
    dist = tmp_path / "dist"
    built = _sh(sys.executable, "-m", "pip", "wheel", "-v", "--no-deps",
                "--no-build-isolation", "-w", dist, REPO)
    assert built.returncode == 0, built.stderr[-3000:]
    log = built.stdout + built.stderr
    assert "would be ignored" not in log and "is absent from the `packages`" not in log
    wheel, = dist.glob("walkassist-*.whl")

    venv = tmp_path / "venv"
    assert _sh(sys.executable, "-m", "venv", venv).returncode == 0
    bin_ = venv / "bin"
    installed = _sh(bin_ / "python", "-m", "pip", "install", "--quiet", "--no-compile",
                    "-c", REPO / "requirements.lock", wheel)
    assert installed.returncode == 0, installed.stderr[-3000:]

    empty = tmp_path / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items()
           if k not in ("WALKASSIST_FMU_DIR", "PYTHONPATH", "VIRTUAL_ENV")}
    env.update(XDG_CACHE_HOME=str(tmp_path / "cache"), HOME=str(tmp_path / "home"))
    where = _sh(bin_ / "python", "-c", "import walkassist; print(walkassist.__file__)",
                cwd=empty, env=env)
    assert where.stdout.startswith(str(venv)), where
    version = _sh(bin_ / "python", "-m", "walkassist", "--version", cwd=empty, env=env)
    assert version.returncode == 0 and version.stdout.startswith("walkassist ")

    first = _sh(bin_ / "walkassist", "run", "--scenario", "paper-flat-16", cwd=empty,
                env=env, timeout=900)
    assert first.returncode == 0, first.stderr[-3000:]
    cache = tmp_path / "cache" / "walkassist" / "fmus"
    folder, = cache.iterdir()
    assert first.stderr.splitlines() == [
        f"walkassist: building the FMUs into {folder} (first use of this version)"]
    assert "(goal reached)" in first.stdout
    recording, = (empty / "runs").glob("paper-flat-16-*.mcap")
    # the cache holds what `walkassist build` makes of the same sources, byte for byte
    for name, path in fmu_paths.items():
        assert (hashlib.sha256((folder / f"{name}.fmu").read_bytes()).digest()
                == hashlib.sha256(path.read_bytes()).digest()), name

    info = _sh(bin_ / "walkassist", "info", recording, cwd=empty, env=env)
    assert info.returncode == 0 and "scenario:   paper-flat-16" in info.stdout
    second = _sh(bin_ / "walkassist", "run", "--scenario", "paper-flat-16", "-o", "b.mcap",
                 "-q", cwd=empty, env=env, timeout=900)
    assert second.returncode == 0 and second.stderr == "" and (empty / "b.mcap").is_file()
