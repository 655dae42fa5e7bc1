"""The README is a front page: short, its scores generated from the committed rows (never typed), its first run what
the main job prints."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from click.testing import CliRunner

from empbench.boards.front_page import FIRST_RUN, markers, write_blocks
from empbench.cli import main

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"


def _outside_generated_blocks(text: str) -> str:
    for name in ("picks", "scores"):
        begin, end = markers(name)
        text = re.sub(re.escape(begin) + r".*?" + re.escape(end), "", text, flags=re.S)
    return FIRST_RUN.sub("", text)


def test_the_readme_is_short_and_types_no_score():
    text = README.read_text()
    assert len(text.split()) <= 1200
    typed = re.findall(r"(?<![\w.])-?\d\.\d{3,}(?![\w.])", _outside_generated_blocks(text))
    assert not typed, f"scores typed by hand outside the generated blocks: {typed}"
    assert not re.search(r"\b(I|we) (ran|did|tried)\b", text)


def test_the_readme_blocks_are_what_empbench_leaderboard_writes(tmp_path):
    """The committed README is current: regenerating its blocks from the committed rows changes nothing, and a block
    edited by hand is put back."""
    shutil.copytree(REPO / "leaderboards", tmp_path / "leaderboards")
    readme = tmp_path / "README.md"
    readme.write_text(README.read_text())
    assert write_blocks(readme, tmp_path / "leaderboards") is None
    begin, _ = markers("scores")
    readme.write_text(README.read_text().replace(begin, begin + "\n| typed | by | hand |"))
    assert write_blocks(readme, tmp_path / "leaderboards") == readme
    assert readme.read_text() == README.read_text()


def test_the_first_run_block_is_what_the_main_job_prints(tmp_path, monkeypatch):
    match = FIRST_RUN.search(README.read_text())
    assert match is not None
    estimator, env, block = match.groups()
    shown = [line for line in block.splitlines() if line.startswith("  ")]
    assert len(shown) >= 5
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(main, ["run", estimator, env, "--no-progress"])
    assert result.exit_code == 0, result.output
    printed = [line for line in result.stdout.splitlines() if line.startswith("  ")]
    assert printed[: len(shown)] == shown


def test_every_user_doc_is_short_and_speaks_of_what_was_run():
    """docs/ is user documentation (the research record lives in research/): each page at most about 10 KB, none in
    the first person."""
    pages = sorted((REPO / "docs").glob("*.md"))
    assert pages
    long = {p.name: p.stat().st_size for p in pages if p.stat().st_size > 10 * 1024}
    assert not long, f"user docs over 10 KB (move the record to research/): {long}"
    first_person = [p.name for p in pages if re.search(r"\b(I|we) (ran|did|tried)\b", p.read_text())]
    assert not first_person, first_person
