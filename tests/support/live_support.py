"""Test support for the live view: a real recording of ``paper-flat-16`` and a
``walkassist`` command started in the background whose server URL is read from its
stderr (every wait bounded)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from walkassist.app import run_scenario
from walkassist.fmu_build.build import ensure_built, is_up_to_date
from walkassist.app.visualisation import walk_assist_logger

_URL = re.compile(r"ws://\S+")
_MAIN = "import sys; from walkassist.cli import main; sys.exit(main())"


REPO = Path(__file__).resolve().parents[2]
_PAPER = ("walker", "human_paper", "controller")


@pytest.fixture(scope="session")
def paper_fmu_dir(tmp_path_factory) -> Path:
    """A folder of current builds of the paper's FMUs (``build/fmus`` when current)."""
    built = REPO / "build" / "fmus"
    if all(is_up_to_date(built / f"{n}.fmu", n) for n in _PAPER):
        return built
    out = tmp_path_factory.mktemp("paper_fmus")
    ensure_built(out, list(_PAPER))
    return out


@pytest.fixture(scope="session")
def paper_recording(tmp_path_factory, paper_fmu_dir) -> Path:
    """A recording of the whole ``paper-flat-16`` run (9.45 s simulated)."""
    path = tmp_path_factory.mktemp("live") / "flat16.mcap"
    run_scenario("paper-flat-16", fmu_dir=paper_fmu_dir, observers=[walk_assist_logger(path)])
    return path


class Background:
    """``walkassist ARGS`` in a child process; :attr:`url` once it listens."""

    def __init__(self, *args: str, env: dict | None = None) -> None:
        full_env = dict(os.environ, OPENBLAS_NUM_THREADS="1", **(env or {}))
        self.process = subprocess.Popen(
            [sys.executable, "-c", _MAIN, *args], stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, env=full_env)
        self.stderr_lines: list[str] = []
        self.url = None

    def wait_url(self, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while self.url is None and time.monotonic() < deadline:
            line = self.process.stderr.readline()
            if not line:
                break
            self.stderr_lines.append(line)
            found = _URL.search(line)
            if found:
                self.url = found.group(0)
        if self.url is None:
            self.process.kill()
            out, err = self.process.communicate(timeout=10)
            raise AssertionError(f"no server URL: {''.join(self.stderr_lines)}{err}{out}")
        return self.url

    def finish(self, timeout: float = 120.0) -> tuple[int, str, str]:
        try:
            out, err = self.process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            out, err = self.process.communicate(timeout=10)
        return self.process.returncode, out, "".join(self.stderr_lines) + err

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.process.poll() is None:
            self.process.kill()
            self.process.communicate(timeout=10)
