"""The run folder's life cycle (empbench.running.runs): unique ids under concurrency, rerunnable provenance, seeds."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from empbench.base.errors import EmpbenchError
from empbench.cli import main
from empbench.running import provenance, runs

EMPBENCH = [sys.executable, "-c", "from empbench.cli import main; main()"]


def test_three_concurrent_identical_runs_all_produce_results(tmp_path, data_dir):
    """Three identical `empbench run analytic pendulum --seed 0 --out D` at once (they share a second, and a cold
    reference cache): each ends with its own whole run folder, and none prints a traceback. The pendulum on its
    9 x 9 test grid keeps the three cold reference computations to seconds."""
    out = tmp_path / "D"
    pendulum = str(data_dir / "pendulum_9x9.xml")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([*EMPBENCH, "run", "analytic", pendulum, "--seed", "0", "--out", str(out),
                               "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for _ in range(3)]
    done = [p.communicate(timeout=600) for p in procs]
    for p, (_stdout, stderr) in zip(procs, done):
        assert p.returncode == 0 and "Traceback" not in stderr, stderr
    folders = sorted(p for p in out.iterdir())
    assert len(folders) == 3 and not any(p.name.endswith(".partial") for p in folders)
    metrics = [json.loads((f / "metrics.json").read_text()) for f in folders]
    assert len({m["run_id"] for m in metrics}) == 3
    assert len({m["metrics"]["spearman"] for m in metrics}) == 1  # same seed, same result


def test_a_taken_name_gets_the_next_free_id(tmp_path):
    stamp_of = {}
    for _ in range(3):
        run_id, staging = runs.claim_run_id(tmp_path, "x-seed0")
        stamp_of[run_id] = staging
        assert staging.is_dir() and staging.name == f".{run_id}.partial"
    if len({i.split("-")[0].split(".")[0] for i in stamp_of}) == 1:  # all three within one second
        assert sorted(i.split("-")[0].partition(".")[2] for i in stamp_of) == ["", "2", "3"]
    # a finished run of the same name (its staging folder already renamed away) is not reused either
    for staging in stamp_of.values():
        staging.rename(tmp_path / staging.name[1:].removesuffix(".partial"))
    run_id, _ = runs.claim_run_id(tmp_path, "x-seed0")
    assert run_id not in stamp_of


def test_a_failed_run_keeps_its_error_and_its_name(tmp_path):
    with pytest.raises(RuntimeError):
        with runs.staged(tmp_path, "boom", description="", error_fields={"estimator": "e"},
                         command=["empbench", "run"]) as run:
            run.stage = "fit"
            raise RuntimeError("broken")
    error = json.loads((run.dir / "error.json").read_text())
    assert run.dir.parent == tmp_path and error["run_id"] == run.dir.name and error["stage"] == "fit"
    assert error["estimator"] == "e" and "RuntimeError: broken" in error["error"]


def test_provenance_commands_hold_nothing_machine_specific():
    cmd = ["empbench", "run", "latent", "pendulum", "--out", "/home/me/x", "--leaderboard", "/home/me/leaderboards",
           "--seed", "1", "--out=/tmp/y"]
    assert provenance.rerunnable(cmd) == ["empbench", "run", "latent", "pendulum", "--leaderboard", "leaderboards",
                                    "--seed", "1"]
    assert provenance.provenance(cmd)["command"] == provenance.rerunnable(cmd)


def test_the_commit_is_dirty_for_code_changes_only(tmp_path):
    """Rows record the commit they ran at: result files and prose written beside a run leave it clean, a changed
    code file marks it ``-dirty``."""
    import subprocess

    def git(*args: str) -> None:
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    files = {"empbench/a.py": "x = 1\n", "docs/a.md": "a\n", "research/n.md": "n\n", "README.md": "r\n",
             "leaderboards/r.json": "{}\n"}
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    git("init", "-q")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "start")
    head = provenance.git_commit(tmp_path / "empbench")
    assert head is not None and len(head) == 40
    for name in ("docs/a.md", "research/n.md", "README.md", "leaderboards/r.json"):
        (tmp_path / name).write_text("changed\n")
    assert provenance.git_commit(tmp_path / "empbench") == head
    (tmp_path / "empbench/a.py").write_text("x = 2\n")
    assert provenance.git_commit(tmp_path / "empbench") == head + "-dirty"


@pytest.mark.parametrize("seed", [-1, 2**32, 2**64 + 5, True, 1.5])
def test_seed_range_is_refused_naming_the_flag_and_limit(seed):
    with pytest.raises(EmpbenchError, match=r"--seed must be a whole number from 0 to 4294967295.*smaller seed"):
        runs.check_seed(seed)


@pytest.mark.parametrize("command", ["run analytic pendulum", "rl analytic pendulum --steps 10"])
def test_a_seed_beyond_64_bits_is_one_line_on_every_command(tmp_path, command):
    result = CliRunner().invoke(main, [*command.split(), "--seed", str(2**70), "--out", str(tmp_path)])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "--seed must be a whole number from 0 to 4294967295" in result.output
    assert not list(Path(tmp_path).iterdir())  # refused before anything was written


def test_every_subcommand_shares_one_error_policy(tmp_path):
    for args in (["sweep", "--estimators", "nope", "--envs", "pendulum", "--out", str(tmp_path / "s")],
                 ["rl", "nope", "pendulum", "--out", str(tmp_path)], ["run", "analytic", "nope"]):
        result = CliRunner().invoke(main, args)
        assert result.exit_code == 2, (args, result.output)
        assert result.output.startswith("error: unknown ") and "Traceback" not in result.output
