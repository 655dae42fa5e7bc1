"""The ``identity`` encoder: the raw state as network features (:class:`empbench.learning.nn.StateFeatures`),
(cos, sin) for each wrapped angle and raw / scale for the rest. It has nothing to fit."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from empbench.contract.estimator import FitContext
from empbench.contract.scene import Scene
from empbench.learning.nn import StateFeatures


class StateCodes:
    """Raw states (n, d) -> features (n, d + number of wrapped angles) float32."""

    def __init__(self, scene: Scene) -> None:
        self.features = StateFeatures(scene.spec.state_scale, scene.spec.state_wrap)
        self.code_dim = self.features.dim

    def encode(self, observations: np.ndarray) -> np.ndarray:
        return self.features(torch.from_numpy(np.asarray(observations))).numpy()

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        return {}, {}


def fit(scene: Scene, settings: dict[str, Any], seed: int, context: FitContext) -> StateCodes:
    return StateCodes(scene)


def load(scene: Scene, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> StateCodes:
    return StateCodes(scene)
