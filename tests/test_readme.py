"""The README's fenced commands marked `<!-- readme-test: fast -->` run as written and succeed."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BLOCKS = re.findall(r"<!-- readme-test: fast -->\s*```bash\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
COMMANDS = [line for block in BLOCKS for line in block.strip().splitlines()]


def test_readme_has_fast_commands():
    assert len(BLOCKS) >= 3 and len(COMMANDS) >= 5


@pytest.mark.parametrize("command", COMMANDS)
def test_readme_command_runs(command, tmp_path):
    # The README writes its examples' files under /tmp/swarm_readme; here each test writes under its own
    # directory, so that another user's earlier run (who owns /tmp/swarm_readme) cannot make it fail.
    (tmp_path / "out").mkdir()
    argv = shlex.split(command.replace("/tmp/swarm_readme", str(tmp_path / "out")))
    assert argv[:2] == ["python", "-m"], command
    r = subprocess.run([sys.executable, *argv[1:], *([f"hydra.run.dir={tmp_path}/run"] if "=" in command else [])],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
