"""The per-user FMU cache: the FMUs of an installed ``walkassist``, built on first use.

A ``pip install``-ed walkassist ships the FMUs' sources, not the FMUs. The first run
that needs them without an FMU folder builds every FMU once into

    $XDG_CACHE_HOME/walkassist/fmus/<version>-<sources digest>/   (~/.cache if unset)

with one log line (``walkassist: building the FMUs ...``). The build is reproducible,
so these are the same bytes as ``walkassist build`` writes from the same sources; the
key (package version and :func:`~walkassist.fmu_build.build.sources_digest`) changes
whenever the sources, the build or pythonfmu do, and an old folder is never reused.
A folder is built under a temporary name and renamed when complete, so processes that
start together (sweep workers, two shells) never see half a cache: the first rename
wins, the others' builds are discarded.

Each use marks its folder (its modification time); a new build removes the folders of
other versions and sources that no process has used for :data:`UNUSED_DAYS` days (and
temporary folders of builds that died), so upgrades do not pile up FMUs. Removing one
too many costs a rebuild on its next use, nothing else.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from pathlib import Path

from .. import __version__
from .build import build_all, sources_digest

__all__ = ["UNUSED_DAYS", "cache_root", "cache_key", "cached_fmu_dir", "prune_cache"]

_log = logging.getLogger(__name__)

#: A cache folder of other sources unused for this many days is removed by the next build.
UNUSED_DAYS = 30


def cache_root() -> Path:
    """``$XDG_CACHE_HOME/walkassist/fmus``, else ``~/.cache/walkassist/fmus``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "walkassist" / "fmus"


def cache_key() -> str:
    """``<version>-<sources digest>``: the name of the current sources' cache folder."""
    return f"{__version__}-{sources_digest()}"


def cached_fmu_dir(*, build: bool = True) -> Path:
    """The cache folder of the current sources, holding every FMU.

    Parameters
    ----------
    build : bool, default True
        Build the FMUs (one log line at INFO) when the folder does not exist yet.
        False: return the path whether or not it exists.

    Raises
    ------
    ModelBuildError
        A slave that does not build (nothing is left in the cache then).
    """
    folder = cache_root() / cache_key()
    if folder.is_dir():
        _mark_used(folder)
        return folder
    if not build:
        return folder
    _log.info("building the FMUs into %s (first use of this version)", folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    try:
        build_all(tmp)
        try:
            os.rename(tmp, folder)
        except OSError:
            if not folder.is_dir():  # not a concurrent build that finished first
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    prune_cache(keep=folder)
    return folder


def prune_cache(*, keep: Path, unused_days: float = UNUSED_DAYS) -> list[Path]:
    """Remove the cache folders beside ``keep`` that were not used for ``unused_days``
    days (by their modification time, which each use renews); return those removed."""
    limit = time.time() - unused_days * 86400.0
    removed = []
    for other in keep.parent.iterdir():
        try:
            stale = other != keep and other.is_dir() and other.stat().st_mtime < limit
        except OSError:  # removed meanwhile by another process
            continue
        if stale:
            shutil.rmtree(other, ignore_errors=True)
            removed.append(other)
            _log.info("removed the FMU cache %s (unused for %g days)", other, unused_days)
    return removed


def _mark_used(folder: Path) -> None:
    try:
        os.utime(folder)
    except OSError:  # a read-only cache still serves
        pass
