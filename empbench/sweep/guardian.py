"""A guardian process that takes a private Ray instance down when the sweep driver dies, even by SIGKILL.

Ray's own fate-sharing stops the raylet and GCS of a killed driver, but a worker process that is starting up or
busy in a cell can outlive them (seen in the SIGKILL test: a ``default_worker.py`` still alive 20 s after the
driver). The driver therefore starts ``python -m empbench.sweep.guardian`` with a pipe on its stdin whose other
end only the driver holds. When the driver exits for any reason the pipe reaches end-of-file, and the guardian
SIGKILLs every process whose command line mentions the private instance's temp dir (given in the
``EMPBENCH_GUARD_DIR`` environment variable, never in the guardian's own command line), until none is left.
Used only for the private local instance; a cluster reached by ``--address`` cleans up a dead driver's job itself.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ENV = "EMPBENCH_GUARD_DIR"


def processes_mentioning(text: str) -> list[int]:
    """Pids of live processes (not this one) whose command line contains ``text`` (from /proc)."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        if text.encode() in cmd:
            pids.append(int(entry))
    return pids


def reap(text: str, *, settle: float = 1.0, limit: float = 30.0) -> int:
    """SIGKILL every process mentioning ``text`` until none has appeared for ``settle`` seconds; returns the count."""
    killed = 0
    quiet_since = time.monotonic()
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        pids = processes_mentioning(text)
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
                killed += 1
            except (ProcessLookupError, PermissionError):
                pass
        if pids:
            quiet_since = time.monotonic()
        elif time.monotonic() - quiet_since >= settle:
            break
        time.sleep(0.1)
    return killed


def start(temp_dir: Path) -> subprocess.Popen[bytes] | None:
    """Start a guardian for the Ray instance whose files live in ``temp_dir``; close its stdin to release it."""
    if not Path("/proc").is_dir():  # pragma: no cover - not Linux: rely on Ray's own fate-sharing
        return None
    env = {**os.environ, ENV: str(temp_dir)}
    return subprocess.Popen([sys.executable, "-m", "empbench.sweep.guardian"], stdin=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True)


def release(guard: subprocess.Popen[bytes] | None, *, timeout: float = 30.0) -> None:
    """After a clean shutdown: let the guardian sweep up any straggler and wait for it."""
    if guard is None:
        return
    try:
        if guard.stdin is not None:
            guard.stdin.close()
        guard.wait(timeout=timeout)
    except subprocess.TimeoutExpired:  # pragma: no cover
        guard.kill()


def main() -> int:
    """Wait for end-of-file on stdin (the driver is gone or done), then reap the instance's processes."""
    text = os.environ.get(ENV)
    if not text:
        return 2
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # only the pipe decides
    try:
        while sys.stdin.buffer.read(4096):
            pass
    except OSError:
        pass
    reap(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
