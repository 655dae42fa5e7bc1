"""empbench plugin ``contrastive``: the InfoNCE lower bound on empowerment (van den Oord et al. 2018, in the
conditional form of the empowerment literature).

From each start of the scene's reset distribution, K action sequences from a fixed source (uniform on the declared
action box) go through the channel the scene declares; a separable critic f(s, a, s') is trained with InfoNCE,
the other sequences from the *same* start as negatives, so the bound is on I(a; s' | s) of that source, in nats, and
never above log K. Registers, through the public hook as any third-party plugin:

* ``contrastive`` (observation="pixels"): the codes of a shared encoder (the ``pca`` encoder by default;
  ``--encoder learned`` for the learned one);
* ``contrastive-state`` (observation="state"): the raw state.

Both declare ``needs_simulator=False``: the estimate at a state is an amortised head c(s) regressed on the bound,
read from the observation alone (see :mod:`empbench_contrastive.estimator`). Presets: ``cpu`` (default), ``tiny``,
``paper`` (:mod:`empbench_contrastive.presets`).
"""

from __future__ import annotations

import empbench
from empbench.contract.registry import deferred, lazy_exports
from empbench_contrastive.presets import DEFAULT_PRESET, INFO, STATE_INFO

__all__ = ["register_estimators", "ContrastiveEstimator"]
ESTIMATOR = "empbench_contrastive.estimator:ContrastiveEstimator"
__getattr__ = lazy_exports({"ContrastiveEstimator": ESTIMATOR})  # listing the plugin imports no torch


@empbench.hookimpl
def register_estimators(register) -> None:
    """Register ``contrastive`` (pixels) and ``contrastive-state`` (state)."""
    register("contrastive", deferred(ESTIMATOR, observation="pixels"), observation="pixels", needs_simulator=False,
             presets=INFO, default_preset=DEFAULT_PRESET, takes_encoder=True,
             description="InfoNCE lower bound from pixels (fixed PCA embedding): separable critic, negatives from "
                         "the same start, uniform source; amortised head at evaluation; nats, <= log K")
    register("contrastive-state", deferred(ESTIMATOR, observation="state"), observation="state",
             needs_simulator=False, presets=STATE_INFO, default_preset=DEFAULT_PRESET,
             description="InfoNCE lower bound from the raw state, same bound as 'contrastive'")
