"""docs/suite.md and `empbench metrics` say what the code does: the caps from their constants, the one resolution,
each metric's undefined cases."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from empbench.cli import main
from empbench.maths.alphabets import MAX_ENUMERATED
from empbench.maths.metrics import RESOLUTION
from empbench_reference.compute import MAX_ALPHABET

DOC = Path(__file__).resolve().parents[1] / "docs" / "suite.md"


def test_suite_doc_states_the_caps_and_the_resolution_from_the_code_and_stays_short():
    text = DOC.read_text()
    assert len(text.encode()) < 10_000
    assert f"{MAX_ALPHABET:,}" in text and "MAX_ALPHABET" in text
    assert f"{MAX_ENUMERATED:,}" in text and "MAX_ENUMERATED" in text
    assert f"{RESOLUTION:g} nats" in text and "undef`" not in text


def test_metrics_command_prints_every_metrics_undefined_cases():
    from empbench.contract.registry import get_plugins

    out = CliRunner().invoke(main, ["metrics"])
    assert out.exit_code == 0, out.output
    for name, info in get_plugins().metrics.items():
        assert name in out.output and info.needs.describe() in out.output
    assert "another channel" in out.output and "tie at the top" in out.output
