"""Presets of the contrastive (InfoNCE) estimator: the representation, network sizes, the number of sequences per
start K (which sets the bound's ceiling log K), the data budget and the training schedule. Each preset's tier,
purpose and measured fit cost are in :data:`INFO`; the measurements behind them are in ``research/``.

The pixel estimator reads the ``pca`` encoder fitted to ``pca_frames`` reset-state frames (4x4-pooled, blurred 1 px,
top ``d_z`` directions; with all 64 directions the critic memorised the pendulum's training sets), the state
estimator the ``identity`` encoder. One torch thread: deterministic under a seed. Any field can be overridden:
``ContrastiveEstimator(scene, preset="cpu", per_start=256)``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from empbench.contract.estimator import preset_named
from empbench.contract.presets import PresetInfo


@dataclasses.dataclass(frozen=True)
class Preset:
    """One configuration of the contrastive estimator (see module docstring)."""

    name: str
    # --- data: sets of K sequences from one start, collected once before training
    per_start: int = 64                             # K (state): sequences per start, the negatives' pool
    per_start_pixels: int = 16                      # K (pixels)
    starts: int = 4_096                             # training starts (state)
    starts_pixels: int = 4_096                      # training starts (pixels)
    heldout: int = 512                              # fresh starts drawn after training to report the bound
    # --- networks
    hidden: tuple[int, ...] = (128, 128)            # widths of the two critic towers and the amortised head
    d_critic: int = 32                              # dimension of the separable product phi(s, s') . psi(s, a)
    critic: str = "separable"                       # state critic: "separable" (two MLP towers) or "gaussian"
    critic_pixels: str = "gaussian"                 # pixel critic (see empbench_contrastive.model)
    # --- representation (pixels): a registered encoder; for "pca" its settings are the fields below
    pixel_encoder: str = "pca"
    encoder_settings: dict[str, Any] | None = None  # None: "pca" from the fields below; else the encoder's defaults
                                                    # updated with these
    pool: int = 4
    blur: float = 1.0
    d_z: int = 16                                   # principal directions kept
    pca_frames: int = 4_096                         # reset-state frames the embedding is fitted to
    # --- training
    steps: int = 3_000
    batch_starts: int = 16                          # starts per step (each with its K sequences)
    lr: float = 1e-3
    grad_clip: float = 10.0
    threads: int | None = 1                         # torch.set_num_threads during fit (None: leave it)
    log_every: int = 10
    checkpoint_every: int = 1_000
    eval_chunk: int = 4096
    render_chunk: int = 1024                        # end frames rendered (and embedded) at once


PRESETS: dict[str, Preset] = {
    "cpu": Preset(name="cpu"),
    "tiny": Preset(name="tiny", per_start=16, per_start_pixels=8, starts=64, starts_pixels=24, heldout=16,
                   hidden=(32,), d_critic=8, d_z=8, pca_frames=64, steps=30, batch_starts=4, log_every=5,
                   checkpoint_every=10, render_chunk=64),
    "paper": Preset(name="paper", per_start=256, per_start_pixels=256, starts=65_536, starts_pixels=16_384,
                    heldout=2_048, hidden=(512, 512), d_critic=128, d_z=128, pca_frames=16_384, steps=20_000,
                    batch_starts=64, lr=3e-4, threads=None, checkpoint_every=2_000, render_chunk=4096),
}
DEFAULT_PRESET = "cpu"
_PAPER = PresetInfo("paper", "experimental", "GPU-scale: K = 256 (ceiling 5.55 nats), 65,536 starts, 512-wide critics",
                    "not measured")
_TINY = PresetInfo("tiny", "smoke-test", "seconds: checks that the pipeline runs; its numbers mean nothing")
INFO: dict[str, PresetInfo] = {p.name: p for p in (
    PresetInfo("cpu", "experimental", "InfoNCE on the fixed PCA codes, K = 16 sequences per start (bound <= 2.77 "
               "nats); ranks the tunnel, not the pendulum", "127 s pendulum, 71 s tunnel (1 thread, Intel Xeon)"),
    _PAPER, _TINY)}
STATE_INFO: dict[str, PresetInfo] = {p.name: p for p in (
    PresetInfo("cpu", "recommended", "InfoNCE on the state, K = 64 sequences per start (bound <= 4.16 nats): the best "
               "estimator without the simulator where the state is observed", "83 s pendulum, 141 s tunnel (1 thread, "
               "Intel Xeon)"),
    _PAPER, _TINY)}


def get_preset(name: str, **overrides: object) -> Preset:
    """The named preset with optional field overrides; an unknown name raises with suggestions."""
    return preset_named(PRESETS, name, "contrastive", **overrides)
