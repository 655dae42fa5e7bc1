"""Concurrent writers of one leaderboard folder (empbench.base.locks): every writer holds the folder's lock, and the
tables are regenerated from the result files read inside it, so the last table lists every result; a lock held too
long is one clear error; a killed holder never leaves a stale lock."""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import sys
import threading
import time
from contextlib import nullcontext
from pathlib import Path

import pytest

from empbench.base.errors import EmpbenchError
from empbench.base.locks import LOCK_NAME, LockTimeout, folder_lock, lock_timeout

DATA = Path(__file__).parent / "data"
PENDULUM_9 = str(DATA / "pendulum_9x9.xml")
EMPBENCH = [sys.executable, "-c", "from empbench.cli import main; main()"]
HOOKS = DATA / "sitecustomize_hooks"


def _table_seeds(table: str, estimator: str) -> set[int]:
    """The seeds a table lists for ``estimator``: its accuracy row's seeds, and its provenance rows' (one each)."""
    found = re.findall(rf"^\| {estimator} \| default \| ([\d,]+) \|", table, re.M)
    return {int(s) for group in found for s in group.split(",")}


def test_four_concurrent_recording_runs_leave_a_table_that_lists_every_seed(tmp_path, warm_cache):
    """Four `empbench run analytic ENV --seed S --leaderboard L` at once (S = 0..3): each writes its result file and
    regenerates L/<env>.md under the lock, so the table the last one leaves lists all four seeds. (The figures, drawn
    by matplotlib and not what is tested, are stubbed in the four processes: tests/data/sitecustomize_hooks.)"""
    board = tmp_path / "board"
    env = {**os.environ, "EMPBENCH_CACHE": str(warm_cache), "OMP_NUM_THREADS": "1", "EMPBENCH_TEST_STUB_FIGURES": "1",
           "PYTHONPATH": os.pathsep.join([str(HOOKS), *filter(None, [os.environ.get("PYTHONPATH")])])}
    procs = [subprocess.Popen([*EMPBENCH, "run", "analytic", PENDULUM_9, "--seed", str(seed), "--out",
                               str(tmp_path / "out"), "--leaderboard", str(board), "--no-progress"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for seed in range(4)]
    done = [p.communicate(timeout=600) for p in procs]
    for p, (_out, err) in zip(procs, done):
        assert p.returncode == 0 and "Traceback" not in err, err
    results = sorted((board / "results" / "pendulum_9x9" / "analytic").glob("*.json"))
    assert [r.name for r in results] == [f"default-seed{s}.json" for s in range(4)]
    table = (board / "pendulum_9x9.md").read_text()
    assert _table_seeds(table, "analytic") == {0, 1, 2, 3}
    assert "| analytic | default | 0,1,2,3 |" in table  # the accuracy row lists every seed too


@pytest.mark.parametrize("locked", [True, False], ids=["locked", "control without the lock"])
def test_regeneration_reads_the_results_inside_the_lock(tmp_path, warm_cache, monkeypatch, stub_figures, locked):
    """Four writers in threads, each recording a row and then regenerating the table, with the first to read the
    results made the slowest to write the table. Under the lock the table lists every seed; the control, with the
    lock taken away, leaves the stale table the issue describes (so the test can fail)."""
    import empbench.boards.leaderboard as leaderboard
    import empbench.running.records as records
    from empbench.running.runner import RunConfig, run

    monkeypatch.setenv("EMPBENCH_CACHE", str(warm_cache))
    first = run(RunConfig("analytic", PENDULUM_9, out=tmp_path / "out", progress=False)).record
    rows = [dataclasses.replace(first, seed=s, run_id=f"{first.run_id}-{s}") for s in range(4)]
    if not locked:
        monkeypatch.setattr(records, "folder_lock", lambda *a, **k: nullcontext())
        monkeypatch.setattr(leaderboard, "folder_lock", lambda *a, **k: nullcontext())
    render = leaderboard.render_env_table
    delay = {}

    def slow_render(slug, results, **kwargs):  # the thread that read first writes last
        time.sleep(delay[threading.get_ident()])
        return render(slug, results, **kwargs)

    monkeypatch.setattr(leaderboard, "render_env_table", slow_render)
    board = tmp_path / "board"

    def writer(i: int) -> None:
        delay[threading.get_ident()] = 0.4 - 0.1 * i
        time.sleep(0.05 * i)
        records.record_into(board, rows[i])
        leaderboard.regenerate(board, envs=["pendulum_9x9"])

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    seeds = _table_seeds((board / "pendulum_9x9.md").read_text(), "analytic")
    if locked:
        assert seeds == {0, 1, 2, 3}
    else:
        assert seeds != {0, 1, 2, 3}


def test_a_lock_held_too_long_is_one_clear_error(tmp_path):
    held, release = threading.Event(), threading.Event()

    def holder() -> None:
        with folder_lock(tmp_path, purpose="regenerate the tables", what="leaderboard folder"):
            held.set()
            release.wait(30)

    thread = threading.Thread(target=holder)
    thread.start()
    held.wait(10)
    try:
        t0 = time.monotonic()
        with pytest.raises(LockTimeout) as caught:
            with folder_lock(tmp_path, timeout=0.3, what="leaderboard folder"):
                pass
        assert 0.3 <= time.monotonic() - t0 < 10
        message = str(caught.value)
        assert f"leaderboard folder {tmp_path} stayed locked by process {os.getpid()}" in message
        assert "regenerate the tables" in message and "EMPBENCH_LOCK_TIMEOUT" in message
    finally:
        release.set()
        thread.join(10)
    with folder_lock(tmp_path, timeout=1):  # free again
        with folder_lock(tmp_path, timeout=0):  # and re-entrant within a thread
            pass


def test_a_killed_holder_leaves_no_stale_lock(tmp_path):
    code = (f"from empbench.base.locks import folder_lock\nimport time\n"
            f"with folder_lock({str(tmp_path)!r}):\n    print('held', flush=True)\n    time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
        with pytest.raises(LockTimeout, match=f"process {proc.pid}"):
            with folder_lock(tmp_path, timeout=0.2):
                pass
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    assert (tmp_path / LOCK_NAME).is_file()  # the file stays; the lock went with its process
    with folder_lock(tmp_path, timeout=5):
        pass


def test_the_lock_timeout_variable_is_checked(monkeypatch):
    monkeypatch.setenv("EMPBENCH_LOCK_TIMEOUT", "soon")
    with pytest.raises(EmpbenchError, match="EMPBENCH_LOCK_TIMEOUT must be a number of seconds >= 0, got 'soon'"):
        lock_timeout()
    monkeypatch.setenv("EMPBENCH_LOCK_TIMEOUT", "2.5")
    assert lock_timeout() == 2.5
