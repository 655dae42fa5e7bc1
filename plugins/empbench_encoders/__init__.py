"""empbench plugin ``encoders``: the shared representations every estimator can take by name.

* ``pca`` (pixels): a fixed linear embedding, the top ``d_z`` principal directions of pooled and blurred frames
  (:class:`empbench.learning.nn.PCAEncoder`), fitted once to frames of the scene: of random-policy trajectories
  (``source="trajectories"``, the latent estimator's own data) or of reset states (``source="resets"``). Nothing in
  training can warp its metric. It is affine in pooled pixel sums (``affine_map()``), which makes evaluation one
  matrix product.
* ``identity`` (state): the raw state as network features, (cos, sin) for wrapped angles and raw / scale otherwise.

Registered through the public ``register_encoders`` hook, as a third party's would be; listing it imports no torch.
"""

from __future__ import annotations

from collections.abc import Callable

import empbench
from empbench.contract.registry import deferred

PCA_SETTINGS = {"d_z": 64, "pool": 4, "blur": 1.0, "frames": 4096, "source": "trajectories", "trajectories": 3200,
                "steps": 25, "heldout_fraction": 0.1}


@empbench.hookimpl
def register_encoders(register: Callable[..., None]) -> None:
    register("pca", fit=deferred("empbench_encoders.pca:fit"), load=deferred("empbench_encoders.pca:load"),
             observation="pixels", settings=PCA_SETTINGS,
             description="fixed PCA of pooled, blurred frames (top d_z directions); frozen; affine in pooled pixels")
    register("identity", fit=deferred("empbench_encoders.state:fit"), load=deferred("empbench_encoders.state:load"),
             observation="state", settings={},
             description="the raw state as features: (cos, sin) of wrapped angles, raw / scale otherwise")
