"""Seed torch without importing it: a run that never uses torch should not pay its ~2 s import.

:func:`seed_torch` seeds torch now if it is already imported, and otherwise the moment anything imports it
(a one-shot import hook). Nothing can draw from torch's generators before torch is imported, so the two are
the same: every estimator, built-in or third-party, sees torch seeded exactly as if it had been seeded first.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from types import ModuleType
from typing import Any


def seed_torch(seed: int) -> None:
    """``torch.manual_seed(seed)`` now if torch is imported, else as soon as it is (no-op if not installed)."""
    if "torch" in sys.modules:
        sys.modules["torch"].manual_seed(seed)
        return
    for finder in list(sys.meta_path):  # a later seed replaces an earlier pending one
        if isinstance(finder, _SeedOnImport):
            sys.meta_path.remove(finder)
    sys.meta_path.insert(0, _SeedOnImport(seed))


class _SeedOnImport(importlib.abc.MetaPathFinder):
    """Finds nothing itself; wraps the real loader of ``torch`` so that it is seeded once it has loaded."""

    def __init__(self, seed: int) -> None:
        self.seed = seed

    def find_spec(self, fullname: str, path: Any, target: ModuleType | None = None) -> Any:
        if fullname != "torch":
            return None
        sys.meta_path.remove(self)  # one shot, and the search below does not come back here
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        loader, seed = spec.loader, self.seed
        run = loader.exec_module

        def exec_module(module: ModuleType) -> None:
            run(module)
            module.manual_seed(seed)

        loader.exec_module = exec_module  # type: ignore[method-assign]  # this loader serves torch alone
        return spec
