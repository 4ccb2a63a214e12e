"""README.md and docs/: what they tell a user to type works as written: every import
line, the modules the analysis doc names, the wheel line, the ignored dist/, and the
viewer check's need, checked before it downloads anything."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
#: ``from walkassist... import ...`` / ``import walkassist...``, in a code block or in
#: backticks; up to the closing backtick or the end of the line
_IMPORT = re.compile(r"(?:^|`)\s*((?:from walkassist[\w.]* import [\w, ]+)|"
                     r"(?:import walkassist[\w.]*))", re.M)


def _import_lines() -> list[tuple[str, str]]:
    found = []
    for path in DOCS:
        for match in _IMPORT.finditer(path.read_text()):
            found.append((path.name, match.group(1).strip().rstrip(",")))
    return found


def test_the_docs_show_imports():
    lines = [line for _, line in _import_lines()]
    assert "from walkassist.recording import load_run" in lines
    assert len(lines) >= 3


@pytest.mark.parametrize("doc, line", _import_lines())
def test_every_import_line_of_the_docs_works(doc, line):
    done = subprocess.run([sys.executable, "-c", line], capture_output=True, text=True)
    assert done.returncode == 0, f"{doc}: {line}: {done.stderr.strip().splitlines()[-1:]}"


def test_the_analysis_doc_names_modules_that_exist():
    text = (REPO / "docs" / "analysis.md").read_text()
    table = text[text.index("## Modules"):].split("\n\n")[1]
    named = re.findall(r"^\| `([\w./]+)`", table, re.M)
    assert "metrics.py" in named and "walkassist.recording" in named
    for name in named:
        if name.endswith(".py"):
            assert (REPO / "analysis" / name).is_file(), name
        else:
            __import__(name)
    assert "`recording/reader.py`" in table and (REPO / "recording" / "reader.py").is_file()


def test_the_wheel_line_builds_the_project_alone_and_dist_is_ignored():
    readme = (REPO / "README.md").read_text()
    assert "`pip wheel --no-deps . -w dist`" in readme and "`pip wheel . -w" not in readme
    if shutil.which("git") and (REPO / ".git").exists():
        done = subprocess.run(["git", "-C", str(REPO), "check-ignore", "-q",
                               "dist/walkassist-0.1.0-py3-none-any.whl"])
        assert done.returncode == 0


def test_make_demo_says_where_the_command_is():
    done = subprocess.run(["make", "-n", "-C", str(REPO), "demo"], capture_output=True,
                          text=True)
    assert "the walkassist command is .venv/bin/walkassist (or run 'source .venv/bin/activate' " \
           "first)" in done.stdout
    readme = (REPO / "README.md").read_text()
    assert "`.venv/bin/walkassist ...`" in readme and "`source .venv/bin/activate`" in readme


def test_the_viewer_check_asks_for_chromium_before_it_downloads(tmp_path):
    """Without chromium on PATH: its one line, exit 2, and no npm install begun."""
    bin_dir = tmp_path / "bin"  # make and a shell, no chromium, no npm
    bin_dir.mkdir()
    for tool in ("make", "sh"):
        (bin_dir / tool).symlink_to(shutil.which(tool))
    viewer = tmp_path / "viewer"
    done = subprocess.run(["make", "-C", str(REPO), f"VIEWER={viewer}", "viewer-check"],
                          capture_output=True, text=True, env={"PATH": str(bin_dir)},
                          timeout=120)
    assert done.returncode != 0
    assert "viewer-check needs Debian's chromium (apt-get install chromium)" in done.stdout
    assert not viewer.exists()
