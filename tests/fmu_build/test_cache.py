"""fmu_build/cache.py: the per-user FMU cache, built on first use, same bytes as the build."""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import time

from fmu_support import fmu_paths  # noqa: F401 (fixture)
from walkassist import __version__
from walkassist.fmu_build.build import discover_slaves, sources_digest
from walkassist.fmu_build.cache import UNUSED_DAYS, cache_key, cache_root, cached_fmu_dir


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_built_once_into_the_user_cache(tmp_path, monkeypatch, caplog, fmu_paths):  # noqa: F811
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert cache_root() == tmp_path / "cache" / "walkassist" / "fmus"
    assert cache_key() == f"{__version__}-{sources_digest()}"
    assert not cached_fmu_dir(build=False).exists()
    # folders of older versions: one unused for longer than UNUSED_DAYS, one recently
    # used, and the remains of a build that died long ago
    cache_root().mkdir(parents=True)
    old, recent, dead = (cache_root() / n for n in ("0.0.1-aaaa", "0.0.2-bbbb",
                                                   ".0.0.1-cccc-tmp"))
    for folder, age_days in ((old, UNUSED_DAYS + 1), (recent, UNUSED_DAYS - 1),
                             (dead, UNUSED_DAYS + 5)):
        folder.mkdir()
        (folder / "walker.fmu").write_bytes(b"old")
        past = time.time() - age_days * 86400
        os.utime(folder, (past, past))
    with caplog.at_level(logging.INFO, logger="walkassist"):
        folder = cached_fmu_dir()
    notes = [r.getMessage() for r in caplog.records]
    assert str(folder) in notes[0] and "building the FMUs" in notes[0]
    assert sorted(notes[1:]) == sorted(f"removed the FMU cache {p} (unused for "
                                       f"{UNUSED_DAYS:g} days)" for p in (old, dead))
    assert recent.is_dir() and not old.exists() and not dead.exists()
    shutil.rmtree(recent)
    assert folder == cache_root() / cache_key()
    # every FMU, byte for byte what `walkassist build` makes of the same sources
    assert sorted(p.stem for p in folder.glob("*.fmu")) == discover_slaves()
    for name, built in fmu_paths.items():
        assert _sha(folder / f"{name}.fmu") == _sha(built), name
    # nothing else is left in the cache (the temporary build folder is gone)
    assert [p.name for p in cache_root().iterdir()] == [folder.name]
    caplog.clear()
    past = time.time() - 10 * 86400
    os.utime(folder, (past, past))
    with caplog.at_level(logging.INFO, logger="walkassist"):
        assert cached_fmu_dir() == folder
    assert not caplog.records  # the second use builds nothing
    assert folder.stat().st_mtime > past + 9 * 86400  # and marks the folder used


def test_home_cache_without_xdg(tmp_path, monkeypatch):
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert cache_root() == tmp_path / ".cache" / "walkassist" / "fmus"


def test_digest_follows_the_sources(monkeypatch):
    names = discover_slaves()
    assert sources_digest() == sources_digest(names)
    assert sources_digest(names[:1]) != sources_digest(names)
