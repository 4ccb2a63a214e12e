"""Shared by every test folder: the helper modules of ``tests/support/`` (C FMUs built in
the test, recordings written by hand, the npm MCAP reader, fixtures) import by name."""

import sys
from pathlib import Path

from walkassist.blas import use_one_blas_thread

use_one_blas_thread()  # as the walkassist command does: before numpy is imported
sys.path.insert(0, str(Path(__file__).resolve().parent / "support"))

from recordings import active_mcap, straight_mcap  # noqa: E402, F401  (fixtures)
