"""The docs say what is true: every ``empbench`` command in a fenced block of README.md and docs/ either runs here, as
written, in a scratch folder, or is marked as not run with the reason; and every relative link resolves.

A block line (or the line before a block's commands) carries ``# not run: REASON`` to mark what follows in that block
as not run (a long fit, a run folder of the reader's, a server); a command's own trailing ``# not run: REASON`` marks
that command alone. A block is a recipe: the commands of one block run in order in one folder, with a time limit,
and each must exit 0. Python examples that carry the line ``# run by tests/test_docs.py`` are run as well."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"^[ \t]*```[^\n]*\n(.*?)^[ \t]*```", re.S | re.M)
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")
NOT_RUN = re.compile(r"#\s*not run:\s*(\S.*)$")
PROMPT = re.compile(r"^(?:\$\s*)?(?:\.venv/bin/)?(empbench\s.*)$")
RUN_TIMEOUT = 240


def documented_blocks() -> list[tuple[str, int, list[tuple[str, str | None]]]]:
    """(doc, block number, [(command, reason it is not run or None)]) for every fenced block with an ``empbench``
    command. A block is a recipe: its commands run in order, in one folder."""
    out = []
    for doc in DOCS:
        for number, block in enumerate(FENCE.findall(doc.read_text())):
            reason = None
            commands = []
            for raw in block.splitlines():
                line = raw.strip()
                marked = NOT_RUN.search(line)
                if line.startswith("#"):
                    reason = marked.group(1) if marked else reason
                    continue
                match = PROMPT.match(line)
                if not match:
                    continue
                command = NOT_RUN.sub("", match.group(1)).strip()
                command = command.split(" && ")[0].strip()  # a chained set-up line's first command is the one shown
                commands.append((command, marked.group(1) if marked else reason))
            if commands:
                out.append((doc.relative_to(REPO).as_posix(), number, commands))
    return out


BLOCKS = documented_blocks()
TO_RUN = [(doc, number, [c for c, reason in commands if reason is None])
          for doc, number, commands in BLOCKS if any(reason is None for _, reason in commands)]
PYTHON = re.compile(r"^[ \t]*```python\n(.*?)^[ \t]*```", re.S | re.M)
PYTHON_RUN_MARK = "# run by tests/test_docs.py"


def test_the_docs_show_commands_and_say_why_the_unrun_ones_are_not_run():
    assert sum(len(commands) for *_, commands in BLOCKS) >= 10
    for doc, _, commands in BLOCKS:
        for command, reason in commands:
            assert reason is None or len(reason) >= 8, f"{doc}: `{command}` is marked not run without a reason"


def _scratch(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "leaderboards").symlink_to(REPO / "leaderboards")  # commands that read the committed boards
    for folder in ("tests", "envs_xml", "docs"):
        (tmp_path / folder).symlink_to(REPO / folder)
    return {**os.environ, "EMPBENCH_CACHE": str(tmp_path / "cache")}


@pytest.mark.parametrize(("doc", "number", "commands"), TO_RUN,
                         ids=[f"{d}:{n}:{c[0][:50]}" for d, n, c in TO_RUN])
def test_each_documented_block_runs_as_written(doc, number, commands, tmp_path):
    exe = Path(sys.executable).with_name("empbench")
    env = _scratch(tmp_path)
    for command in commands:
        argv = [str(exe), *shlex.split(command, comments=True)[1:]]
        done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=RUN_TIMEOUT, env=env)
        assert done.returncode == 0, (f"{doc} block {number}: `{command}` exited {done.returncode}:\n"
                                      f"{done.stdout[-2000:]}\n{done.stderr[-2000:]}")


MARKED_PYTHON = [(doc.relative_to(REPO).as_posix(), code) for doc in DOCS
                 for code in PYTHON.findall(doc.read_text()) if PYTHON_RUN_MARK in code]


@pytest.mark.parametrize(("doc", "code"), MARKED_PYTHON, ids=[d for d, _ in MARKED_PYTHON])
def test_marked_python_examples_run(doc, code, tmp_path):
    env = _scratch(tmp_path)
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT, env=env)
    assert done.returncode == 0, f"{doc}: the example exited {done.returncode}:\n{done.stderr[-3000:]}"


def test_the_gymnasium_example_in_the_rl_docs_is_run():
    assert any(doc == "docs/rl.md" and "gymnasium:" in code for doc, code in MARKED_PYTHON)


def test_every_relative_link_resolves():
    broken = []
    for doc in [*DOCS, *sorted((REPO / "research").glob("*.md")), REPO / "CONTRIBUTING.md", REPO / "CHANGELOG.md",
                REPO / "benchmarks" / "README.md"]:
        if not doc.is_file():
            continue
        text = FENCE.sub("", doc.read_text())
        for target in (a or b for a, b in LINK.findall(text)):
            if re.match(r"^[a-z]+:", target) or target.startswith("#"):
                continue
            path = (doc.parent / target.split("#")[0]).resolve()
            if not path.exists():
                broken.append(f"{doc.relative_to(REPO)}: {target}")
    assert not broken, "links that lead nowhere: " + "; ".join(broken)
