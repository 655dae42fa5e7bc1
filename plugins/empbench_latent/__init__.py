"""empbench plugin ``latent``: latent water-filling empowerment (Zhao, Tiomkin & Abbeel 2019).

Registers two estimators through the public ``register_estimators`` hook, as any third-party plugin would:

* ``latent`` (observation="pixels"): CNN encoder of the stacked frames -> z, MLP encoder of the k-step action
  sequence -> b, MLP z -> A(z) (d_z x d_b), image and action decoders, trained with the seed's loss; E(s) is the
  Gaussian water-filling capacity of A(z(s)), in nats.
* ``latent-state`` (observation="state"): the same model with MLP encoder/decoder of the raw state.

Presets: see :mod:`empbench_latent.presets` (``paper``, ``cpu``, ``cpu-pca``, ``seed-cpu``, ``cpu-whiten``, the
``learned*`` family, ``tiny``). ``latent`` defaults to ``cpu-pca`` (a fixed PCA embedding of blurred frames; the
learned CNN of ``cpu`` does not yet rank pendulum states), ``latent-state`` to ``cpu``. ``readout="alphabet"`` (the
``learned-alphabet`` preset) replaces water-filling by a head nonlinear in the actions read out over the action
alphabet (:mod:`empbench_latent.alphabet`).
"""

from __future__ import annotations

import empbench
from empbench.contract.registry import deferred, lazy_exports
from empbench_latent.presets import DEFAULT_PRESETS, PRESETS

__all__ = ["register_estimators", "LatentEstimator"]
ESTIMATOR = "empbench_latent.estimator:LatentEstimator"
__getattr__ = lazy_exports({"LatentEstimator": ESTIMATOR})  # listing the plugin imports no torch


@empbench.hookimpl
def register_estimators(register) -> None:
    register("latent", deferred(ESTIMATOR, observation="pixels"), observation="pixels", needs_simulator=False,
             presets=tuple(PRESETS), default_preset=DEFAULT_PRESETS["pixels"],
             description="latent water-filling from pixels (Zhao, Tiomkin & Abbeel 2019): CNN or PCA z, "
                         "linear-in-action latent dynamics A(z) b, Gaussian channel capacity of A(z), nats")
    register("latent-state", deferred(ESTIMATOR, observation="state"), observation="state", needs_simulator=False,
             presets=tuple(PRESETS), default_preset=DEFAULT_PRESETS["state"],
             description="latent water-filling from the raw state (MLP encoder), same model and loss as 'latent'")
