"""The package layers of docs/architecture.md: imports between the sub-packages of
``walkassist`` are at module level and follow the DAG; the master names no application.

Read from the sources with :mod:`ast`, so that a new import anywhere is checked.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: folder -> sub-package name under ``walkassist`` (pyproject.toml's package-dir).
PACKAGES = {"walkassist": "", "models": "models", "fmu_build": "fmu_build", "cosim": "cosim",
            "recording": "recording", "app": "app", "analysis": "analysis", "sweep": "sweep"}

#: package -> the packages it may import at module level ("" is the root: errors,
#: ``__version__``, which every package may use). docs/architecture.md, "Layout".
ALLOWED = {
    "models": {""},
    "fmu_build": {"", "models"},
    "recording": {""},
    "cosim": {"", "recording"},
    "analysis": {"", "recording", "cosim", "models"},
    "app": {"", "cosim", "recording", "analysis", "fmu_build", "models"},
    "sweep": {"", "app", "analysis", "cosim", "recording", "models"},
}

#: The CLI dispatcher imports each subcommand when it runs (a fast ``--help``).
LAZY_IMPORTS_ALLOWED = {"walkassist/cli.py"}

#: Violations being removed by work in progress (file -> why). An entry that no longer
#: matches a violation fails the test: remove it with the fix.
KNOWN_VIOLATIONS: dict[str, str] = {}


def _modules():
    for folder, package in PACKAGES.items():
        for path in sorted((REPO / folder).rglob("*.py")):
            yield path, package


def _imported_package(node: ast.AST, path: Path, package: str) -> str | None:
    """The walkassist sub-package an import names, None for a third-party one."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    elif node.level == 0:
        names = [node.module or ""]
    else:  # relative: resolve against the module's own package path
        parts = [package] if package else []
        parts += list(path.relative_to(REPO / (package or "walkassist")).parts[:-1])
        up = node.level - 1
        base = parts[:len(parts) - up] if up else parts
        if node.module:
            base = base + node.module.split(".")
        elif node.names:
            base = base + [node.names[0].name] if not base else base
        names = ["walkassist." + ".".join(base) if base else "walkassist"]
    if isinstance(node, ast.ImportFrom) and names == ["walkassist"]:
        # ``from walkassist import models`` / ``from .. import models``
        subs = [a.name for a in node.names if a.name in ALLOWED]
        names = [f"walkassist.{subs[0]}"] if subs else names
    for name in names:
        if name == "walkassist" or name.startswith("walkassist."):
            rest = name.split(".")[1:]
            return rest[0] if rest and rest[0] in ALLOWED else ""
    return None


def _imports(tree: ast.Module):
    """(node, at_module_level) for every import of a module."""
    top = set(id(n) for n in tree.body)
    for stmt in tree.body:  # module level, also inside if/try at module level
        if isinstance(stmt, (ast.If, ast.Try)):
            top.update(id(n) for n in ast.walk(stmt) if isinstance(n, (ast.Import, ast.ImportFrom)))
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node, id(node) in top


def _violations():
    problems = []
    for path, package in _modules():
        rel = path.relative_to(REPO).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=rel)
        for node, at_top in _imports(tree):
            target = _imported_package(node, path, package)
            if target is None or target == package:
                continue
            if not at_top and target and rel not in LAZY_IMPORTS_ALLOWED:
                problems.append(f"{rel}:{node.lineno}: imports walkassist.{target} inside a "
                                "function (import it at module level)")
            elif package and target not in ALLOWED[package]:
                allowed = ", ".join(sorted(t or "walkassist" for t in ALLOWED[package]))
                problems.append(f"{rel}:{node.lineno}: {package} may not import "
                                f"walkassist.{target} (allowed: {allowed})")
    return problems


def test_imports_between_packages_follow_the_layers():
    problems = _violations()
    known = [p for p in problems if p.split(":")[0] in KNOWN_VIOLATIONS]
    stale = set(KNOWN_VIOLATIONS) - {p.split(":")[0] for p in known}
    assert not stale, f"fixed, remove from KNOWN_VIOLATIONS: {sorted(stale)}"
    unknown = [p for p in problems if p not in known]
    assert not unknown, "\n".join(unknown)


def test_the_allowed_imports_form_a_dag():
    seen: dict[str, int] = {}

    def visit(p, stack):
        if seen.get(p) == 1:
            pytest.fail("cycle in ALLOWED: " + " -> ".join(stack + [p]))
        if seen.get(p) == 2:
            return
        seen[p] = 1
        for q in ALLOWED.get(p, ()):
            if q:
                visit(q, stack + [p])
        seen[p] = 2

    for p in ALLOWED:
        visit(p, [])


def test_the_checker_sees_a_violation(tmp_path):
    # the check itself can fail: a function-level cross-package import and a
    # forbidden module-level one, resolved like the real modules
    tree = ast.parse("from ..app import scenarios\n"
                     "def f():\n    from ..analysis import metrics\n")
    found = [(_imported_package(n, REPO / "cosim" / "x.py", "cosim"), top)
             for n, top in _imports(tree)]
    assert sorted(found, key=str) == sorted([("app", True), ("analysis", False)], key=str)
    assert "app" not in ALLOWED["cosim"] and "analysis" not in ALLOWED["cosim"]
