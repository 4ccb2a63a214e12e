"""What a test needs from the machine beyond the Python packages: a C compiler, Node.js
and npm, an optional package, a build product.

A missing need skips the test that has it, with a reason naming what is missing, so the
suite runs on a bare machine. Under CI (``CI=true``, as ``.ci/run`` sets it) a missing
need fails the test instead: ``.ci/run`` installs every need, so a skip there would hide
a test that never ran.
"""

from __future__ import annotations

import importlib
import os
import shutil
from types import ModuleType
from typing import NoReturn

import pytest

__all__ = ["on_ci", "missing", "require_tool", "require_module"]


def on_ci() -> bool:
    """``CI`` is set to true (``true``, ``1`` or ``yes``, any case)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def missing(what: str, purpose: str = "") -> NoReturn:
    """Skip the running test (or, at import, the module) for lack of ``what``, needed
    ``purpose``; fail it under CI."""
    reason = f"{what} is missing" + (f" (needed {purpose})" if purpose else "")
    if on_ci():
        pytest.fail(f"{reason}; CI=true: every test must run", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


def require_tool(name: str, purpose: str) -> str:
    """The path of the program ``name`` on PATH, needed ``purpose`` (e.g. "to compile
    the C test FMUs"); skips (fails under CI) without it."""
    path = shutil.which(name)
    if path is None:
        missing(name, purpose)
    return path


def require_module(name: str, purpose: str) -> ModuleType:
    """The imported module ``name``, needed ``purpose``; skips (fails under CI) without it."""
    try:
        return importlib.import_module(name)
    except ImportError:
        missing(f"the Python module {name}", purpose)
