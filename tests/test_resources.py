"""Resource checks before any allocation: each too-large request is refused naming the field and the limit, and
suggests a smaller value (the seed range is tests/test_runs.py's)."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from empbench.base.errors import EmpbenchError
from empbench.cli import main
from empbench.contract.scene import MAX_GRID_STATES, SceneError
from empbench_reference.compute import MAX_ALPHABET, ReferenceEstimator, check_alphabet


def test_a_grid_over_the_state_limit_is_refused_with_a_smaller_shape(pendulum):
    with pytest.raises(SceneError, match=rf"empbench:grid_shape 1000 1000 holds 1000000 grid states, over the "
                                         rf"limit of {MAX_GRID_STATES}; declare a smaller grid, e.g. "
                                         r"empbench:grid_shape 500 500"):
        pendulum.grid((1000, 1000))
    assert pendulum.grid((500, 500)).points.shape == (250_000, 2)  # the suggestion itself is accepted


def test_a_reference_alphabet_over_the_limit_is_refused_naming_levels(pendulum):
    with pytest.raises(EmpbenchError, match=rf"reference levels 8: 8\^5 = 32768 action sequences per state, over "
                                            rf"the limit of {MAX_ALPHABET}; pass --levels 6 \(or fewer\)"):
        check_alphabet(pendulum, 8)
    check_alphabet(pendulum, 6)  # 7776 sequences: allowed


def test_a_horizon_too_long_for_any_alphabet_is_refused_at_build(pendulum):
    long = pendulum.with_channel(horizon=20)  # 2^20 sequences even at 2 levels
    with pytest.raises(EmpbenchError, match=r"2\^20 = 1048576 .* shorten the horizon: 20 steps"):
        ReferenceEstimator(long, preset="coarse")


def test_the_memory_estimate_is_refused_before_allocation(pendulum, monkeypatch):
    import os

    pages = {"SC_AVPHYS_PAGES": 1000, "SC_PAGE_SIZE": 4096}  # 4 MB free: too little for 3^5 sequences' matrices
    monkeypatch.setattr(os, "sysconf", lambda name: pages[name])
    with pytest.raises(EmpbenchError, match=r"243 action sequences per state need about .* GiB, more than the "
                                            r"0\.0 GiB of memory available; pass --levels 2 \(or fewer\)"):
        check_alphabet(pendulum, 3)


@pytest.mark.parametrize("args, message", [
    (["reference", "pendulum", "--levels", "9", "--no-refine"], "reference levels 9: 9^5 = 59049"),
    (["run", "analytic", "pendulum", "--horizon", "40"], "2^40 = 1099511627776"),
])
def test_the_cli_refuses_in_one_line_before_writing(tmp_path, args, message):
    result = CliRunner().invoke(main, [*args, *(["--out", str(tmp_path)] if args[0] == "run" else [])])
    assert result.exit_code == 2 and message in result.output and "Traceback" not in result.output
    assert not list(tmp_path.iterdir())
