"""Presets of the variational estimator: network sizes, the sampling budget and the training schedule.

* ``cpu`` (default): pixel encoder 2x2-pooled 32x32 frames, convs 16-32-64 (the latent estimator's cpu design,
  built by :class:`empbench.learning.nn.PixelEncoder`), d_z = 64; MLP heads 128-128; full-covariance Gaussian
  source omega and planning distribution q over the k*nu-dimensional pre-squash action sequence. Each training
  step draws ``envs`` fresh action sequences from omega in the env (``envs_state`` for the state variant) and
  takes one on-policy gradient step on them (no replay). A fixed number of steps on one torch
  thread (``threads=1``): deterministic under a seed. Measured (seed 0, 2 shared cores): ``variational-state``
  pendulum fit 77 s, Spearman 0.86; ``variational`` (pixels) pendulum fit 359 s, and it learns no bound yet
  (docs/variational.md).
* ``cpu-pca``: the cpu sizes and budget with the latent estimator's *fixed* embedding instead of the learned CNN
  (:class:`empbench.learning.nn.PCAEncoder`: frames 4x4-averaged to 16x16, blurred 1 px, projected on their top
  d_z = 64 principal directions, fitted once to ``pca_frames`` reset-state frames before training). q sees the end
  point as the displacement of its code, standardised from the first batch, as the state variant sees the state's.
  The same embedding as ``latent``'s default ``cpu-pca``, so the two methods can be compared encoder for encoder.
  Committed rows (seeds 0-2 at 27df121): double_tunnel Spearman 0.418 +- 0.075 with a real bound of ~1 nat (the
  CNN: 0.012, no bound); pendulum 0.005 +- 0.060, no bound (docs/variational.md says why).
* ``tiny``: for tests, a second or two.

Any field can be overridden: ``VariationalEstimator(scene, preset="cpu", steps=500)``.
"""

from __future__ import annotations

import dataclasses

from empbench.contract.estimator import preset_named


@dataclasses.dataclass(frozen=True)
class Preset:
    """One configuration of the variational estimator (see module docstring)."""

    name: str
    # --- networks
    pool: int = 2                                   # average-pool factor of the 64x64 frames (pixel encoder)
    encoder: str = "cnn"                            # pixels: "cnn" (learned) or "pca" (the latent estimator's fixed
                                                    # PCA embedding of blurred frames, fitted before training)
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


def get_preset(name: str, **overrides: object) -> Preset:
    """The named preset with optional field overrides; an unknown name raises with suggestions."""
    return preset_named(PRESETS, name, "variational", **overrides)
