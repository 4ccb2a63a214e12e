"""Installs the npm packages of tests/js (``@mcap/core``, ``@foxglove/schemas``, ``fzstd``)
into ``build/js`` once, and runs the node scripts of tests/js against them.

The install is ``npm ci`` from the committed package-lock.json, with npm's cache in
``build/npm-cache``; it is redone only when package.json or package-lock.json change.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

from needs import require_tool

ROOT = Path(__file__).resolve().parents[2]
JS_SRC = ROOT / "tests" / "js"
JS_BUILD = ROOT / "build" / "js"
NPM_CACHE = ROOT / "build" / "npm-cache"
SCHEMA_DIR = JS_BUILD / "schemas"


def _lock_digest() -> str:
    h = hashlib.sha256()
    for name in ("package.json", "package-lock.json"):
        h.update((JS_SRC / name).read_bytes())
    return h.hexdigest()


def install() -> Path:
    """Install (if needed) and return the ``node_modules`` folder; dump the schemas."""
    for tool in ("node", "npm"):
        require_tool(tool, "for the MCAP reader tests: Node.js 20 and npm")
    stamp = JS_BUILD / ".installed"
    digest = _lock_digest()
    modules = JS_BUILD / "node_modules"
    if not (stamp.is_file() and stamp.read_text() == digest and modules.is_dir()):
        JS_BUILD.mkdir(parents=True, exist_ok=True)
        for name in ("package.json", "package-lock.json"):
            shutil.copyfile(JS_SRC / name, JS_BUILD / name)
        subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--loglevel=error",
                        "--cache", str(NPM_CACHE)], cwd=JS_BUILD, check=True,
                       timeout=600)
        if SCHEMA_DIR.exists():
            shutil.rmtree(SCHEMA_DIR)
        stamp.write_text(digest)
    if not (SCHEMA_DIR / "SceneUpdate.json").is_file():
        node("dump_schemas.js", str(SCHEMA_DIR))
    return modules


def node(script: str, *args: str, timeout: float = 300) -> str:
    """Run ``tests/js/<script>`` with the installed modules; return its stdout."""
    env = {**os.environ, "NODE_PATH": str(JS_BUILD / "node_modules")}
    out = subprocess.run(["node", str(JS_SRC / script), *args], capture_output=True,
                         text=True, env=env, timeout=timeout)
    if out.returncode != 0:
        raise AssertionError(f"node {script} failed ({out.returncode}):\n{out.stderr}")
    return out.stdout


def foxglove_schema(name: str) -> dict:
    """Foxglove's published JSON Schema of ``foxglove.<name>`` (e.g. ``"Log"``)."""
    return json.loads((SCHEMA_DIR / f"{name}.json").read_text())
