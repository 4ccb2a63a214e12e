"""Kill a crash driver (a script of ``tests/support/`` that prints one integer a line as
it goes) with SIGKILL after it printed a given number of lines."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

__all__ = ["kill_after", "sigkill"]

SUPPORT = Path(__file__).resolve().parent


def kill_after(script: str, n_lines: int, *args: str) -> list[int]:
    """Run ``python tests/support/<script> ARGS...`` (this folder first on PYTHONPATH,
    the caller's after it), SIGKILL it once it printed ``n_lines`` lines; return them."""
    path = os.pathsep.join(p for p in (str(SUPPORT), os.environ.get("PYTHONPATH")) if p)
    proc = subprocess.Popen([sys.executable, str(SUPPORT / script), *args],
                            stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": path})
    printed = []
    try:
        while len(printed) < n_lines:
            line = proc.stdout.readline()
            assert line, f"{script} ended before it was killed"
            printed.append(int(line))
    finally:
        sigkill(proc)
    assert proc.returncode == -signal.SIGKILL
    return printed


def sigkill(proc: subprocess.Popen) -> None:
    """SIGKILL ``proc`` unless it has ended, and reap it."""
    if proc.poll() is None:
        proc.kill()  # SIGKILL on POSIX
    proc.wait(timeout=30)
