"""empbench plugin ``latent``: latent water-filling empowerment (Zhao, Tiomkin & Abbeel 2019).

Registers, through the public hooks as any third-party plugin would:

* the estimator ``latent`` (observation="pixels"): codes z of the frames (a frozen encoder's, or the paper's CNN
  trained with the model), an encoding b of the k-step action sequence, an MLP z -> A(z) (d_z x d_b) trained with
  the paper's loss; E(s) is the Gaussian water-filling capacity of A(z(s)) in nats, or with ``readout="alphabet"``
  the capacity of a head nonlinear in the actions over the action alphabet (:mod:`empbench_latent.alphabet`);
* ``latent-state`` (observation="state"): the same model on the state's features;
* the encoder ``learned``: a pixel encoder started at the PCA of the frames and trained with the paper's loss and a
  decoder isometry term, then frozen (:mod:`empbench_latent.learned`); any estimator can take it
  (``empbench run contrastive pendulum --encoder learned``).

Presets, with their tier and purpose: :mod:`empbench_latent.presets`.
"""

from __future__ import annotations

from collections.abc import Callable

import empbench
from empbench.contract.registry import deferred, lazy_exports
from empbench_latent.presets import DEFAULT_PRESETS, INFO, LEARNED_SETTINGS, STATE_INFO

__all__ = ["register_encoders", "register_estimators", "LatentEstimator"]
ESTIMATOR = "empbench_latent.estimator:LatentEstimator"
__getattr__ = lazy_exports({"LatentEstimator": ESTIMATOR})  # listing the plugin imports no torch


@empbench.hookimpl
def register_estimators(register: Callable[..., None]) -> None:
    register("latent", deferred(ESTIMATOR, observation="pixels"), observation="pixels", needs_simulator=False,
             presets=INFO, default_preset=DEFAULT_PRESETS["pixels"], channel="gaussian", takes_encoder=True,
             description="latent water-filling from pixels (Zhao, Tiomkin & Abbeel 2019): codes z, linear-in-action "
                         "latent dynamics A(z) b, Gaussian channel capacity of A(z), nats")
    register("latent-state", deferred(ESTIMATOR, observation="state"), observation="state", needs_simulator=False,
             presets=STATE_INFO, default_preset=DEFAULT_PRESETS["state"], channel="gaussian", takes_encoder=True,
             description="latent water-filling from the state's features (MLP encoder), same model and loss")


@empbench.hookimpl
def register_encoders(register: Callable[..., None]) -> None:
    register("learned", fit=deferred("empbench_latent.learned:fit"), load=deferred("empbench_latent.learned:load"),
             observation="pixels", settings=LEARNED_SETTINGS,
             description="a pixel encoder started at the PCA of blurred frames, trained with the paper's loss and a "
                         "decoder isometry term (the learned preset's first joint_steps), then frozen")
