"""What names a set of runs: the ``NAME[:PRESET][@SEEDS]`` syntax of ``empbench sweep --estimators``, seed sets
(``0-2``, ``0,3,5``, ``0-2+7``), and the inverse, :func:`sweep_command`, the one ``empbench sweep`` command that
re-creates a set of leaderboard results (the header of ``leaderboards/<env>.md``). Shared by the sweep's grid and
the boards; it imports nothing heavy.
"""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from collections.abc import Iterable, Sequence

from empbench.base.errors import EmpbenchError

_SEED_ITEM = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")
_NAME = re.compile(r"^[A-Za-z0-9_.\-/]+$")


class GridError(EmpbenchError):
    """A sweep grid that cannot be parsed or names nothing to run."""


def parse_seeds(text: str | int | Sequence[int], *, what: str = "--seeds") -> list[int]:
    """``"0-2"`` -> [0, 1, 2]; ``"0,3"`` / ``"0+3"`` -> [0, 3]; a list of ints passes through (sorted, unique)."""
    if isinstance(text, bool):
        raise GridError(f"{what} must be seeds like 0-2 or 0,3,5, got {text!r}")
    if isinstance(text, int):
        items: list[int] = [text]
    elif isinstance(text, (list, tuple)):
        if not all(isinstance(s, int) and not isinstance(s, bool) for s in text):
            raise GridError(f"{what} must be a list of whole numbers, got {text!r}")
        items = list(text)
    elif isinstance(text, str):
        items = []
        for part in re.split(r"[,+]", text):
            m = _SEED_ITEM.match(part)
            if not m:
                raise GridError(f"{what}: cannot read {part.strip()!r} in {text!r}; write seeds like 0-2, 0,3,5 "
                                "or 0-2+7")
            lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
            if hi < lo:
                raise GridError(f"{what}: range {part.strip()!r} runs backwards; write it as {hi}-{lo}")
            items.extend(range(lo, hi + 1))
    else:
        raise GridError(f"{what} must be a string like 0-2 or a list of integers, got {type(text).__name__}")
    if any(s < 0 for s in items):
        raise GridError(f"{what}: seeds must be >= 0, got {text!r}")
    if not items:
        raise GridError(f"{what} is empty; give at least one seed, e.g. 0")
    return sorted(set(items))


def format_seeds(seeds: Iterable[int], *, sep: str = ",") -> str:
    """The shortest spec for a set of seeds: runs of consecutive seeds become ``A-B`` (inverse of parse_seeds)."""
    out: list[str] = []
    ordered = sorted(set(seeds))
    i = 0
    while i < len(ordered):
        j = i
        while j + 1 < len(ordered) and ordered[j + 1] == ordered[j] + 1:
            j += 1
        out.append(str(ordered[i]) if j == i else f"{ordered[i]}-{ordered[j]}")
        i = j + 1
    return sep.join(out)


@dataclasses.dataclass(frozen=True)
class EstimatorSpec:
    """One entry of ``--estimators``: a name with an optional preset and seed override."""

    name: str
    preset: str | None = None
    seeds: tuple[int, ...] | None = None

    def __str__(self) -> str:
        text = self.name + (f":{self.preset}" if self.preset else "")
        return text + (f"@{format_seeds(self.seeds, sep='+')}" if self.seeds else "")


def parse_estimator(text: str) -> EstimatorSpec:
    """``latent:cpu@0-2`` -> EstimatorSpec("latent", "cpu", (0, 1, 2))."""
    raw = text.strip()
    body, _, seeds = raw.partition("@")
    name, _, preset = body.partition(":")
    name, preset = name.strip(), preset.strip()
    if not name or not _NAME.match(name) or (preset and not _NAME.match(preset)) or ("@" in raw and not seeds) \
            or (":" in body and not preset):
        raise GridError(f"--estimators: cannot read {raw!r}; write NAME[:PRESET][@SEEDS], e.g. latent:cpu@0-2")
    return EstimatorSpec(name, preset or None,
                         tuple(parse_seeds(seeds, what=f"seeds of {name!r}")) if seeds else None)


def sweep_command(env: str, results: Iterable[tuple[str, str, int]], *, leaderboard: str = "leaderboards") -> str:
    """The one ``empbench sweep`` command that re-creates these leaderboard results of one env.

    ``results`` are (estimator, preset, seed) triples. Every (estimator, preset) group becomes ``NAME:PRESET``;
    the seed set most groups share becomes ``--seeds``
    and any other group carries its own ``@SEEDS``. Derived from the results alone, so it stays true as
    estimators are added.
    """
    groups: dict[tuple[str, str], set[int]] = {}
    for estimator, preset, seed in results:
        groups.setdefault((estimator, preset), set()).add(int(seed))
    if not groups:
        raise GridError(f"no results for env {env!r} to derive a sweep command from")
    counts = Counter(tuple(sorted(s)) for s in groups.values())
    common = max(counts, key=lambda s: (counts[s], len(s), [-x for x in s]))
    parts = []
    for (est, preset), seeds in sorted(groups.items()):
        spec = EstimatorSpec(est, preset, None if tuple(sorted(seeds)) == common else tuple(sorted(seeds)))
        parts.append(str(spec))
    cmd = f"empbench sweep --envs {env} --estimators {','.join(parts)} --seeds {format_seeds(common)}"
    return cmd + f" --leaderboard {leaderboard}"  # a sweep records into a leaderboard only when asked
