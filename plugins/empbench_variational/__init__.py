"""empbench plugin ``variational``: the Barber-Agakov variational lower bound on empowerment
(Mohamed & Rezende 2015).

I(a; s' | s) >= H(omega(.|s)) + E[log q(a | s, s')], with a neural source omega(a|s) over k-step action sequences
and a neural planning distribution q(a|s,s'), trained on action sequences sampled from omega and executed in the
env from the scene's own reset distribution, through the channel the scene declares (box-bounded actions,
horizon k, Gaussian noise on the scaled end state). Registers, through the public hook as any third-party plugin:

* ``variational`` (observation="pixels"): the latent estimator's CNN encoder of the rendered frames;
* ``variational-state`` (observation="state"): MLP encoders of the raw state.

Both declare ``needs_simulator=False``: the estimate at a state is H(omega(.|s)) + c(s) with an amortised critic
c(s) for E log q, computed from the observation alone (see :mod:`empbench_variational.estimator`).
Presets: ``cpu`` (default) and ``tiny`` (:mod:`empbench_variational.presets`).
"""

from __future__ import annotations

import empbench
from empbench_variational.presets import DEFAULT_PRESET, PRESETS

__all__ = ["register_estimators", "VariationalEstimator"]


def __getattr__(name: str):  # lazy: importing the plugin for listing does not import torch
    if name == "VariationalEstimator":
        from empbench_variational.estimator import VariationalEstimator

        return VariationalEstimator
    raise AttributeError(name)


def _factory(observation: str):
    def factory(scene, *, preset: str = DEFAULT_PRESET, seed: int = 0, device: str = "cpu"):
        from empbench_variational.estimator import VariationalEstimator

        return VariationalEstimator(scene, preset=preset, seed=seed, device=device, observation=observation)

    factory.__name__ = f"variational_{observation}_factory"
    return factory


@empbench.hookimpl
def register_estimators(register) -> None:
    """Register ``variational`` (pixels) and ``variational-state`` (state)."""
    register("variational", _factory("pixels"), observation="pixels", needs_simulator=False,
             presets=tuple(PRESETS), default_preset=DEFAULT_PRESET,
             description="variational lower bound from pixels (Mohamed & Rezende 2015): H(omega) + E log q, "
                         "source and planning networks trained on sampled sequences; amortised critic at "
                         "evaluation, nats")
    register("variational-state", _factory("state"), observation="state", needs_simulator=False,
             presets=tuple(PRESETS), default_preset=DEFAULT_PRESET,
             description="variational lower bound from the raw state (MLP encoders), same bound as 'variational'")
