"""Wall-clock deadlines for code we do not control (plugin imports and hooks, estimator fit/evaluate).

``with deadline(seconds, "what"):`` raises :class:`DeadlineExceeded` in the main thread when the block runs past
``seconds``. It uses ``SIGALRM`` (an interval timer), so it interrupts Python code, sleeps and most blocking
system calls, but not a C extension that holds the GIL without checking for signals. Deadlines nest: an inner
one never outlives an outer one, and the outer timer is restored when the inner block ends. Outside the main
thread, or on platforms without ``SIGALRM``, the block runs without a deadline (``enforced`` is False).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

from empbench.base.errors import EmpbenchError


class DeadlineExceeded(EmpbenchError):
    """A guarded block ran past its deadline; the message names what it was running."""


def can_enforce() -> bool:
    """True where :func:`deadline` can interrupt (the main thread, on a platform with SIGALRM)."""
    return hasattr(signal, "SIGALRM") and threading.current_thread() is threading.main_thread()


@contextmanager
def deadline(seconds: float | None, what: str) -> Iterator[bool]:
    """Run the block with a deadline of ``seconds`` (None or <= 0: no deadline); yields whether it is enforced."""
    if seconds is None or seconds <= 0 or not can_enforce():
        yield False
        return
    outer_remaining, _ = signal.getitimer(signal.ITIMER_REAL)
    outer_handler = signal.getsignal(signal.SIGALRM)
    own = seconds if outer_remaining <= 0 else min(seconds, outer_remaining)
    inner_is_tighter = outer_remaining <= 0 or seconds < outer_remaining
    started = time.monotonic()

    def on_alarm(signum, frame):  # noqa: ANN001 - signal handler signature
        if inner_is_tighter:
            raise DeadlineExceeded(f"{what} did not finish within {seconds:g} s")
        if callable(outer_handler):  # the outer deadline fired first: let it speak
            outer_handler(signum, frame)

    signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, own)
    try:
        yield True
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, outer_handler)
        if outer_remaining > 0:
            left = outer_remaining - (time.monotonic() - started)
            signal.setitimer(signal.ITIMER_REAL, max(left, 1e-3))
