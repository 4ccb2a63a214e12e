"""The package layers of docs/architecture.md: imports between the sub-packages of
``walkassist`` are at module level and follow the DAG; the master names no application;
inside the master, its parts (``cosim/fmi/``, ``cosim/ssp/``, ...) form a DAG of their own.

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

#: The master's parts (a sub-package or module of ``cosim/``, named by its path under
#: ``walkassist.cosim``; a module belongs to the longest name that is a prefix of its
#: own) -> the parts it may import at module level. docs/architecture.md, "The master".
COSIM_ALLOWED = {
    "observer": set(),
    "observer.mcap_log": {"observer"},
    "observer.recorder": {"observer"},
    "fmi": {"observer"},
    "ssp": {"fmi"},
    "isolation": {"fmi", "ssp"},
    "scenario": {"ssp"},
    "manipulator": {"observer", "scenario", "ssp"},
    "algorithm": {"fmi", "ssp"},
    "live": {"observer"},
    "execution": {"algorithm", "fmi", "isolation", "manipulator", "observer", "scenario", "ssp"},
    "api": {"algorithm", "execution", "fmi", "isolation", "manipulator", "observer",
            "observer.recorder", "scenario", "ssp"},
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


def _cosim_part(module: str) -> str | None:
    """The part of the master (a key of :data:`COSIM_ALLOWED`) that the module
    ``walkassist.cosim.X`` belongs to; "" for ``walkassist.cosim`` itself, None for a
    module outside the master or of no declared part."""
    if module == "walkassist.cosim":
        return ""
    if not module.startswith("walkassist.cosim."):
        return None
    rest = module[len("walkassist.cosim."):].split(".")
    for n in range(len(rest), 0, -1):
        if ".".join(rest[:n]) in COSIM_ALLOWED:
            return ".".join(rest[:n])
    return None


def _module_name(path: Path) -> str:
    """``cosim/fmi/slave.py`` -> ``walkassist.cosim.fmi.slave``."""
    rel = path.relative_to(REPO)
    parts = [PACKAGES[rel.parts[0]]] if PACKAGES[rel.parts[0]] else []
    parts += list(rel.parts[1:-1]) + ([] if rel.name == "__init__.py" else [rel.stem])
    return ".".join(["walkassist"] + parts)


def _imported_modules(node: ast.AST, path: Path) -> list[str]:
    """The absolute names of the modules (or packages) an import names, a name imported
    from a package counted as its submodule (``from . import cpu_latency``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if node.level == 0:
        base = node.module or ""
    else:
        here = _module_name(path).split(".")
        package = here if path.name == "__init__.py" else here[:-1]
        up = node.level - 1
        base = ".".join((package[:len(package) - up] if up else package) +
                        ([node.module] if node.module else []))
    return [f"{base}.{a.name}" for a in node.names]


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


def _cosim_violations():
    problems = []
    for path in sorted((REPO / "cosim").rglob("*.py")):
        rel = path.relative_to(REPO).as_posix()
        part = _cosim_part(_module_name(path))
        if part is None:
            problems.append(f"{rel}: belongs to no part of COSIM_ALLOWED (add its part)")
            continue
        if part == "":
            continue  # the package's own exports may name every part
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=rel)
        for node, at_top in _imports(tree):
            for name in _imported_modules(node, path):
                target = _cosim_part(name)
                if target is None and name.startswith("walkassist.cosim."):
                    target = _cosim_part(name.rsplit(".", 1)[0])  # a name, not a module
                if target is None or target == part or target.startswith(part + "."):
                    continue
                if not at_top:
                    problems.append(f"{rel}:{node.lineno}: imports walkassist.cosim.{target} "
                                    "inside a function (import it at module level)")
                elif target not in COSIM_ALLOWED[part]:
                    problems.append(f"{rel}:{node.lineno}: cosim.{part} may not import "
                                    f"cosim.{target or '(the package)'} (allowed: "
                                    f"{', '.join(sorted(COSIM_ALLOWED[part])) or 'none'})")
    return problems


def test_the_masters_parts_import_each_other_along_their_dag():
    problems = _cosim_violations()
    assert not problems, "\n".join(problems)


def test_the_checker_sees_a_violation_inside_the_master():
    # fmi/ may not import the SSP reader, at module level or inside a function; the
    # package's name is resolved like the real modules'
    tree = ast.parse("from ..ssp.reader import read_system\n"
                     "def f():\n    from ..algorithm import Algorithm\n")
    path = REPO / "cosim" / "fmi" / "x.py"
    found = [(_cosim_part(m), top) for n, top in _imports(tree)
             for m in _imported_modules(n, path)]
    assert sorted(found) == [("algorithm", False), ("ssp", True)]
    assert _cosim_part(_module_name(path)) == "fmi"
    assert "ssp" not in COSIM_ALLOWED["fmi"] and "algorithm" not in COSIM_ALLOWED["fmi"]


def test_the_allowed_imports_form_a_dag():
    seen: dict[str, int] = {}

    def visit(p, stack):
        if seen.get(p) == 1:
            pytest.fail("cycle in ALLOWED: " + " -> ".join(stack + [p]))
        if seen.get(p) == 2:
            return
        seen[p] = 1
        for q in graph.get(p, ()):
            if q:
                visit(q, stack + [p])
        seen[p] = 2

    for graph in (ALLOWED, COSIM_ALLOWED):
        seen.clear()
        for p in graph:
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
