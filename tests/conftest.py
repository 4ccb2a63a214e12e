"""Shared by every test folder: the numerics profile (walkassist/blas.py) and the helper
modules of ``tests/support/`` (C FMUs built in the test, recordings written by hand, the
npm MCAP reader, fixtures), which import by name."""

import os
import sys
from pathlib import Path

from walkassist import blas

blas.use_numerics()  # as the walkassist command does: before numpy is imported
sys.path.insert(0, str(Path(__file__).resolve().parent / "support"))

from recordings import active_mcap, straight_mcap  # noqa: E402, F401  (fixtures)


def pytest_configure(config):
    """Restart pytest once when libm's variants need the profile's setting, which glibc
    reads when a process starts (``make test`` and CI start it so already); the capture
    of stdout/stderr is undone first, so that the restarted run writes where this one did."""
    command = blas.restart_command()
    if command is None:
        return
    capture = config.pluginmanager.getplugin("capturemanager")
    if capture is not None:
        capture.stop_global_capturing()
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, command)
