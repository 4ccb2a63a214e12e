"""fmu_build/cache.py: the per-user FMU cache, built on first use, same bytes as the build."""

from __future__ import annotations

import hashlib
import logging

from fmu_support import fmu_paths  # noqa: F401 (fixture)
from walkassist import __version__
from walkassist.fmu_build.build import discover_slaves, sources_digest
from walkassist.fmu_build.cache import cache_key, cache_root, cached_fmu_dir


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_built_once_into_the_user_cache(tmp_path, monkeypatch, caplog, fmu_paths):  # noqa: F811
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert cache_root() == tmp_path / "cache" / "walkassist" / "fmus"
    assert cache_key() == f"{__version__}-{sources_digest()}"
    assert not cached_fmu_dir(build=False).exists()
    with caplog.at_level(logging.INFO, logger="walkassist"):
        folder = cached_fmu_dir()
    notes = [r.getMessage() for r in caplog.records]
    assert len(notes) == 1 and str(folder) in notes[0] and "building the FMUs" in notes[0]
    assert folder == cache_root() / cache_key()
    # every FMU, byte for byte what `walkassist build` makes of the same sources
    assert sorted(p.stem for p in folder.glob("*.fmu")) == discover_slaves()
    for name, built in fmu_paths.items():
        assert _sha(folder / f"{name}.fmu") == _sha(built), name
    # nothing else is left in the cache (the temporary build folder is gone)
    assert [p.name for p in cache_root().iterdir()] == [folder.name]
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="walkassist"):
        assert cached_fmu_dir() == folder
    assert not caplog.records  # the second use builds nothing


def test_home_cache_without_xdg(tmp_path, monkeypatch):
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert cache_root() == tmp_path / ".cache" / "walkassist" / "fmus"


def test_digest_follows_the_sources(monkeypatch):
    names = discover_slaves()
    assert sources_digest() == sources_digest(names)
    assert sources_digest(names[:1]) != sources_digest(names)
