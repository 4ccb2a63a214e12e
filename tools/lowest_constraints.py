"""Print pip constraints that pin every declared requirement to its lowest version.

    python tools/lowest_constraints.py [pyproject.toml] [--extra test ...] > lowest.txt

Each ``name>=X`` (or ``name>=X,<Y``) of ``[build-system].requires``, ``[project].dependencies`` and the named
extras becomes ``name==X`` (extras such as ``dask[distributed]`` dropped from the name: a
constraint names a distribution). ``make test-lowest`` installs the project with these
constraints into ``build/venv-lowest`` and runs the fast tests: the floors in
``pyproject.toml`` are the versions that pass them.
"""

from __future__ import annotations

import argparse
import re
import sys
import tomllib

__all__ = ["lowest_constraints", "main"]

_REQUIREMENT = re.compile(
    r"^\s*([A-Za-z0-9_.-]+)(\[[^\]]*\])?\s*>=\s*([0-9][^,;\s]*)\s*(,\s*<[^,;]*)?\s*$")


def _release(version: str) -> tuple[int, ...]:
    """``"1.2.1"`` -> ``(1, 2, 1)`` (the numeric release; enough to order floors)."""
    return tuple(int(part) for part in re.findall(r"\d+", version.split("+")[0])[:4])


def lowest_constraints(pyproject: dict, extras: list[str]) -> list[str]:
    """``name==floor`` for every requirement with a ``>=`` floor, in declaration order.

    Raises
    ------
    ValueError
        A requirement without a single ``>=`` floor (it could not be tested at its floor).
    """
    project = pyproject["project"]
    requirements = list(pyproject.get("build-system", {}).get("requires", []))
    requirements += project.get("dependencies", [])
    for extra in extras:
        requirements += project.get("optional-dependencies", {})[extra]
    out, bad = {}, []
    for requirement in requirements:
        match = _REQUIREMENT.match(requirement)
        if match is None:
            if re.fullmatch(r"[A-Za-z0-9_.-]+", requirement.strip()):
                continue  # no floor declared (wheel): any version
            bad.append(requirement)
            continue
        key = match.group(1).lower()
        # a name declared twice (a dependency, and an extra that needs more of it): the
        # higher floor, the one the installation must meet
        if key not in out or _release(match.group(3)) > _release(out[key].partition("==")[2]):
            out[key] = f"{match.group(1)}=={match.group(3)}"
    if bad:
        raise ValueError(f"requirements without one '>=' floor: {', '.join(bad)}")
    return list(out.values())


def main(argv: list[str] | None = None) -> int:
    """Print the constraints; exit status 2 for a requirement without a floor."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pyproject", nargs="?", default="pyproject.toml")
    parser.add_argument("--extra", action="append", default=[])
    args = parser.parse_args(argv)
    with open(args.pyproject, "rb") as f:
        data = tomllib.load(f)
    try:
        lines = lowest_constraints(data, args.extra)
    except ValueError as err:
        print(f"lowest_constraints: {err}", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
