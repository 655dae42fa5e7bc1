"""Presets of the contrastive (InfoNCE) estimator: network sizes, the number of sequences per start K (which sets
the bound's ceiling log K), the data budget and the training schedule.

* ``cpu`` (default): 4,096 training starts collected once before training, K = 64 sequences per start from the
  state (ceiling log 64 = 4.16 nats) or K = 16 from pixels (ceiling 2.77 nats; rendering every end point is the
  pixel estimator's cost); critic MLPs 128-128; 3,000 steps of 16 starts. The state critic is separable (two towers,
  a 32-dimensional product); the pixel critic is the ``gaussian`` one (a forward model in the embedding with a
  learned diagonal precision), because the two-tower critic memorised the pixel training sets more (held-out bound
  lower in a development run on the tunnel, 0.57 against 0.61 nats). The pixel estimator reads the latent
  estimator's fixed embedding (:class:`empbench.learning.nn.PCAEncoder`: 4x4-pooled frames, blur 1 px, principal
  directions fitted to 4,096 reset-state frames) cut to its top d_z = 16 directions: the leading part of ``latent``'s
  and ``variational``'s ``cpu-pca`` code (64). With all 64 the critic memorised the pendulum's training sets (held-out
  bound -0.13 nats against +0.006 with 16, development runs on 2,048 sets; tunnel 0.61 and 0.62). One torch thread:
  deterministic under a seed.
* ``tiny``: for tests, a second or two.
* ``paper``: GPU-scale (K = 256, ceiling 5.55 nats; 65,536 starts; 512-wide critics; 20,000 steps of 64 starts).
  It runs on the CPU too (slowly); ``--device cuda`` only moves the networks.

Any field can be overridden: ``ContrastiveEstimator(scene, preset="cpu", per_start=256)``.
"""

from __future__ import annotations

import dataclasses

from empbench.contract.estimator import preset_named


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
    # pixels: the fixed PCA embedding (empbench.learning.nn.PCAEncoder reads these)
    pool: int = 4
    blur: float = 1.0
    d_z: int = 16                                   # principal directions kept (pixels)
    pca_frames: int = 4_096
    conv: tuple[int, ...] = ()                      # (unused: the PCA embedding has no convs; EncoderSpec reads it)
    seed_conv = False                               # (not a field) EncoderSpec reads it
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


def get_preset(name: str, **overrides: object) -> Preset:
    """The named preset with optional field overrides; an unknown name raises with suggestions."""
    return preset_named(PRESETS, name, "contrastive", **overrides)
