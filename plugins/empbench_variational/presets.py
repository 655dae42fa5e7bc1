"""Presets of the variational estimator: the representation, network sizes, the sampling budget and the training
schedule. Each preset's tier, purpose and measured fit cost are in :data:`INFO`; the measurements behind them are in
``research/``.

Each training step draws ``envs`` fresh action sequences from omega in the env (``envs_state`` for the state
variant) and takes one on-policy gradient step on them (no replay); a fixed number of steps on one torch thread,
deterministic under a seed. ``encoder="cnn"`` learns the paper's CNN of the frames with the bound; ``"pca"`` (and any
registered encoder) reads a frozen encoder's codes, for ``pca`` fitted to ``pca_frames`` reset-state frames.
Any field can be overridden: ``VariationalEstimator(scene, preset="cpu", steps=500)``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from empbench.contract.estimator import preset_named
from empbench.contract.presets import PresetInfo


@dataclasses.dataclass(frozen=True)
class Preset:
    """One configuration of the variational estimator (see module docstring)."""

    name: str
    # --- networks
    pool: int = 2                                   # average-pool factor of the 64x64 frames (pixel encoder)
    encoder: str = "cnn"                            # pixels: "cnn" (the model's own CNN, learned with the bound), or
                                                    # a registered encoder whose frozen codes it reads ("pca", ...)
    encoder_settings: dict[str, Any] | None = None  # None: "pca" from the fields below; else the encoder's defaults
                                                    # updated with these
    blur: float = 0.0                               # encoder="pca": Gaussian blur std in pooled pixels
    pca_frames: int = 4096                          # encoder="pca": reset-state frames the embedding is fitted to
    conv: tuple[int, ...] = (16, 32, 64)            # pixel encoder conv widths (4x4, stride 2)
    seed_conv = False                               # (not a field) padded convs (empbench.learning.nn.EncoderSpec)
    d_z: int = 64                                   # observation embedding width (pixels and state)
    state_hidden: tuple[int, ...] = (128, 128)      # state encoder MLP widths
    hidden: tuple[int, ...] = (128, 128)            # omega, q and critic head widths
    init_std: float = 1.0                           # omega's initial std in pre-squash (u) space
    q_init_scale: float = 0.01                      # scale of q's last layer at init (omega's: 0.01)
    log_std_min: float = -5.0                       # clamp of log-std (Cholesky diagonal) of omega and q
    log_std_max: float = 1.0
    # --- sampling in the env
    envs: int = 48                                  # fresh action sequences per step, pixel estimator
    envs_state: int = 128                           # fresh action sequences per step, state estimator
    windows_per_reset: int = 4                      # k-step windows an env runs before it is reset again
    # --- training
    steps: int = 2_000                              # training steps, pixel estimator
    steps_state: int = 3_000                        # training steps, state estimator
    lr: float = 1e-3                                # q, encoder and critic
    lr_omega: float = 3e-4                          # source omega (score-function gradient)
    omega_warmup: int = 200                         # steps that train only q and the critic (omega fixed)
    grad_clip: float = 10.0
    threads: int | None = 1                         # torch.set_num_threads during fit (None: leave it)
    log_every: int = 10
    checkpoint_every: int = 500
    heldout: int = 1024                             # fresh tuples drawn after training to report the bound
    eval_chunk: int = 4096


PRESETS: dict[str, Preset] = {
    "cpu": Preset(name="cpu"),
    "cpu-pca": Preset(name="cpu-pca", encoder="pca", pool=4, blur=1.0, d_z=64),
    "tiny": Preset(
        name="tiny", pool=4, conv=(4, 8), d_z=8, state_hidden=(32,), hidden=(32,), envs=8, envs_state=32,
        steps=40, steps_state=40, omega_warmup=10, log_every=5, checkpoint_every=10,
        heldout=64, eval_chunk=512),
}
DEFAULT_PRESET = "cpu"
_TINY = PresetInfo("tiny", "smoke-test", "seconds: checks that the pipeline runs; its numbers mean nothing")
INFO: dict[str, PresetInfo] = {p.name: p for p in (
    PresetInfo("cpu", "experimental", "the Barber-Agakov bound with a CNN learned from the frames; learns no bound "
               "from pixels yet", "293 s pendulum, 175 s tunnel (1 thread, Intel Xeon)"),
    PresetInfo("cpu-pca", "experimental", "the same bound on the fixed PCA codes: a real bound in the tunnel, none on "
               "the pendulum", "148 s pendulum, 85 s tunnel (1 thread, Intel Xeon)"),
    _TINY)}
STATE_INFO: dict[str, PresetInfo] = {p.name: p for p in (
    PresetInfo("cpu", "experimental", "the Barber-Agakov bound on the state's features",
               "95 s pendulum, 107 s tunnel (1 thread, Intel Xeon)"),
    _TINY)}


def get_preset(name: str, **overrides: object) -> Preset:
    """The named preset with optional field overrides; an unknown name raises with suggestions."""
    return preset_named(PRESETS, name, "variational", **overrides)
