"""The README's code runs as written: every Python block, and every JSON block parses."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

from conftest import REPO

README = (REPO / "README.md").read_text()


def blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_every_python_block_runs(tmp_path):
    code = blocks("python")
    assert code, "the README shows the API"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    for block in code:
        res = subprocess.run(
            [sys.executable, "-c", block],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        assert res.returncode == 0, res.stderr[-2000:]


def test_every_json_block_is_valid_json():
    for block in blocks("json"):
        json.loads(block)


def test_the_two_commands_are_what_ci_runs():
    ci = (REPO / ".ci" / "run").read_text()
    commands = [line for line in blocks("bash")[0].splitlines() if line and line[0] != "#"]
    assert len(commands) == 2
    for c in commands:
        assert c in ci, c
