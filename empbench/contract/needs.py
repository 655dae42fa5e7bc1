"""What a metric needs to be defined (:class:`Needs`), and the one tolerance that judges it (:data:`RESOLUTION`):
part of the metric contract, since a plugin registers its metric with its ``needs``. The judging itself is
:func:`empbench.maths.metrics.undefined_reason` (see that module's docstring for the rules)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

RESOLUTION = 1e-3  # nats: a landscape whose range is below this is constant; states this close to the top tie


@dataclasses.dataclass(frozen=True)
class Needs:
    """When a metric is defined (see module docstring): which landscapes must vary, how many top states it picks
    (they must not tie), whether it is an absolute error (defined only within one channel), and whether it reads
    the truth's certified bracket (defined only where one is known)."""

    varying_estimate: bool = True
    varying_truth: bool = True
    top: Callable[[int], int] | None = None  # states picked at the top, given the number of states
    absolute: bool = False
    bracket: bool = False  # reads the certified bounds [lower, upper] of the truth on every scored state

    def describe(self) -> str:
        """The metric's undefined cases, in words (``empbench metrics`` prints them)."""
        cases = [f"the {what} is constant (range < {RESOLUTION:g} nats)" for what, needed in
                 (("estimate", self.varying_estimate), ("truth", self.varying_truth)) if needed]
        if self.top is not None:
            cases.append(f"more states than it picks tie at the top (within {RESOLUTION:g} nats of the maximum)")
        if self.absolute:
            cases.append("the estimate is of another channel than the truth")
        if self.bracket:
            cases.append("no certified bracket of the truth is known")
        return "undefined where " + "; or ".join(cases) if cases else "always defined"
