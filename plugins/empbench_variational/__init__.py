"""empbench plugin ``variational``: the Barber-Agakov variational lower bound on empowerment
(Mohamed & Rezende 2015).

I(a; s' | s) >= H(omega(.|s)) + E[log q(a | s, s')], with a neural source omega(a|s) over k-step action sequences
and a neural planning distribution q(a|s,s'), trained on action sequences sampled from omega and executed in the
env from the scene's own reset distribution, through the channel the scene declares (box-bounded actions,
horizon k, Gaussian noise on the scaled end state). Registers, through the public hook as any third-party plugin:

* ``variational`` (observation="pixels"): a CNN of the rendered frames learned with the bound, or a shared encoder's
  codes (``--preset cpu-pca``, ``--encoder learned``);
* ``variational-state`` (observation="state"): MLP encoders of the raw state.

Both declare ``needs_simulator=False``: the estimate at a state is H(omega(.|s)) + c(s) with an amortised critic
c(s) for E log q, computed from the observation alone (see :mod:`empbench_variational.estimator`).
Presets, with their tier and purpose: :mod:`empbench_variational.presets`.
"""

from __future__ import annotations

import empbench
from empbench.contract.registry import deferred, lazy_exports
from empbench_variational.presets import DEFAULT_PRESET, INFO, STATE_INFO

__all__ = ["register_estimators", "VariationalEstimator"]
ESTIMATOR = "empbench_variational.estimator:VariationalEstimator"
__getattr__ = lazy_exports({"VariationalEstimator": ESTIMATOR})  # listing the plugin imports no torch


@empbench.hookimpl
def register_estimators(register) -> None:
    """Register ``variational`` (pixels) and ``variational-state`` (state)."""
    register("variational", deferred(ESTIMATOR, observation="pixels"), observation="pixels", needs_simulator=False,
             presets=INFO, default_preset=DEFAULT_PRESET, takes_encoder=True,
             description="variational lower bound from pixels (Mohamed & Rezende 2015): H(omega) + E log q, "
                         "source and planning networks trained on sampled sequences; amortised critic at "
                         "evaluation, nats")
    register("variational-state", deferred(ESTIMATOR, observation="state"), observation="state", needs_simulator=False,
             presets=STATE_INFO, default_preset=DEFAULT_PRESET,
             description="variational lower bound from the raw state (MLP encoders), same bound as 'variational'")
