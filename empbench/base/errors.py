"""Error types shared by the CLI and library, and the 'did you mean' helper for unknown names."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class EmpbenchError(Exception):
    """An error with a message meant for the user: it names the thing at fault and how to fix it."""


class UnknownNameError(EmpbenchError, KeyError):
    """An estimator, env, metric or preset name that is not registered."""

    def __init__(self, kind: str, name: str, known: Iterable[str]) -> None:
        known = sorted(known)
        close = difflib.get_close_matches(name, known, n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        listing = ", ".join(known) if known else "(none installed)"
        self.message = f"unknown {kind} {name!r}.{hint} Known {kind}s: {listing}."
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message
