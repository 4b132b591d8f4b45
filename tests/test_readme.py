"""The fenced commands marked `<!-- readme-test: fast -->` in README.md and docs/*.md run as written and succeed.

The README keeps the quick start and points to docs/ for the rest; the commands that moved there with their
sections (docs/usage.md, docs/research.md, docs/figures.md) run here the same way. The README also keeps its size
(≤ 12 KB) and no table in it or in docs/ is wider than 10 columns."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARKED = re.compile(r"<!-- readme-test: fast -->\s*```bash\n(.*?)```", re.S)
BLOCKS = {path.relative_to(ROOT).as_posix(): MARKED.findall(path.read_text()) for path in DOCS}
# (command, file) pairs, each command once, under the first file that shows it (the README repeats a few of the
# docs' commands).
FIRST: dict[str, str] = {}
for name, blocks in BLOCKS.items():
    for block in blocks:
        for line in block.strip().splitlines():
            FIRST.setdefault(line, name)
COMMANDS = list(FIRST.items())
# The files the marked commands of the old README moved to, and how many each holds at least.
EXPECTED = {"README.md": 5, "docs/usage.md": 2, "docs/research.md": 9, "docs/figures.md": 3, "docs/drift.md": 2}


def test_readme_has_fast_commands():
    assert len(BLOCKS["README.md"]) >= 3 and len(COMMANDS) >= 15
    for name, least in EXPECTED.items():
        assert sum(len(block.strip().splitlines()) for block in BLOCKS[name]) >= least, name


def test_readme_quick_start():
    text = (ROOT / "README.md").read_text()
    quick = re.search(r"## Quick start\n\n```bash\n(.*?)```", text, re.S).group(1)
    assert [line.split("#")[0].strip() for line in quick.strip().splitlines()] == ["make train", "make test"]
    assert len(text.encode()) <= 12 * 1024


def test_no_table_wider_than_10_columns():
    """README, docs and every report (and its appendices): no Markdown table wider than 10 columns."""
    separator = re.compile(r"\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?")
    reports = sorted((ROOT / "experiments").glob("*.md")) + sorted((ROOT / "experiments").glob("*/*.md"))
    for path in [*DOCS, *reports]:
        lines, fenced = path.read_text().splitlines(), False
        for number, line in enumerate(lines):
            fenced ^= line.lstrip().startswith("```")
            if fenced or number == 0 or "|" not in line or not separator.fullmatch(line.strip()):
                continue
            rows = [lines[number - 1]]
            end = number + 1
            while end < len(lines) and lines[end].lstrip().startswith("|"):
                rows.append(lines[end])
                end += 1
            # a cell's `code` and \| are not column borders
            width = max(len(re.sub(r"`[^`]*`", "x", row.replace("\\|", "x")).strip().strip("|").split("|"))
                        for row in rows)
            assert width <= 10, f"{path.relative_to(ROOT)}:{number}: a table of {width} columns"


@pytest.mark.parametrize("command", [command for command, _ in COMMANDS],
                         ids=[f"{name}:{command}" for command, name in COMMANDS])
def test_readme_command_runs(command, tmp_path):
    # The README writes its examples' files under /tmp/swarm_readme; here each test writes under its own
    # directory, so that another user's earlier run (who owns /tmp/swarm_readme) cannot make it fail.
    (tmp_path / "out").mkdir()
    argv = shlex.split(command.replace("/tmp/swarm_readme", str(tmp_path / "out")))
    assert argv[:2] == ["python", "-m"], command
    r = subprocess.run([sys.executable, *argv[1:], *([f"hydra.run.dir={tmp_path}/run"] if "=" in command else [])],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
