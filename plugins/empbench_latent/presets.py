"""Presets of the latent water-filling estimator: model sizes, loss form, data and training budget.

* ``paper``: the seed's layers (Zhao, Tiomkin & Abbeel 2019, appendix): convs 32-64-128-256 (4x4, stride 2) on
  64x64 frames flattened to d_z = 1024, the World-Models style deconv decoder, 512-wide action MLPs, d_b = 32 and
  the A-network 1024-4096-8192-(1024*32) (~300M parameters). Seed loss form (no offset, no stop-gradient, unit
  noise). Meant for a GPU; on a CPU it builds and steps, slowly.
* ``cpu`` (the default of ``latent-state``; ``latent`` defaults to ``cpu-pca``): frames 2x2-averaged to 32x32, convs
  16-32-64, d_z = 32, d_b = 8, a state-dependent offset c(z) (z' = A(z) b + c(z); a shift leaves the capacity
  unchanged), a stop-gradient on the target encoding and the power P = mean ||b||^2 (GUIDE section 4). Budget: a
  fixed 9,000 steps on one torch thread (``threads=1``), ~250-270 s of training for pixels on one core here (~33
  steps/s free, ~24 under load), ~30-40 s for ``latent-state``. Measured with ``empbench run ... --preset cpu --seed
  0`` against the Blahut-Arimoto reference (kt-ba-gh/2), pendulum: ``latent-state`` Spearman +0.78 (latent space;
  its output space: +0.29); ``latent`` (pixels) -0.08 in output space (-0.31 in latent space); double_tunnel,
  pixels: +0.39 output (-0.06 latent), and only the output space puts the narrow tunnel below open space. Hence
  ``space="auto"``: output space for pixels, latent space for the state variant. The learned CNN does not work on
  the pendulum yet, which is why ``latent`` (pixels) defaults to ``cpu-pca``. For scale, against the same reference:
  the *exact* linearised channel in true normalised state coordinates scores +0.998, and the best linear channel of
  the *rendered frames* themselves (per state, a least-squares fit of the true final frames on 48 random action
  sequences spanning the action box, unit pixel noise) +0.85..0.90 at any pooling (1, 2, 4) and blur (0-2 px): the
  pixel metric is not the limit. (An earlier figure of +0.32..0.39 came from finite differences with a tiny step on
  frames rendered without anti-aliasing, which mostly measure pixel quantisation.) What limits the cpu preset is the
  model: its decoded predictions carry 0.13-0.56 of the true frames' action effect (median ratio of the per-state
  fitted channels' norms over training) and order the states by it at -0.3..-0.1 against the truth, whatever the
  readout space. The ceiling figures: ``benchmarks/bench_pixel_ceiling.py``.
* ``seed-cpu``: the cpu sizes and budget with the seed's exact form (no offset, no stop-gradient, P from the scene).
* ``cpu-whiten``: the cpu sizes and budget, data with Gaussian process noise, a learned residual covariance
  Sigma(z) (Gaussian likelihood) and water-filling on Sigma(z)^{-1/2} A(z) restricted to its top ``whiten_rank``
  directions; latent sized near the noise dimension.
* ``cpu-pca`` (the default of ``latent``, from pixels): a *fixed* smooth embedding instead of the learned CNN:
  frames 4x4-averaged to 16x16, blurred (Gaussian, 1 px), projected on their top d_z = 64 principal directions
  (fitted once to the collected frames, stored in the checkpoint; :class:`~empbench_latent.model.PCAEncoder`), with
  the exact linear decoder; b = the action sequence itself (``action_code="identity"``, so P = mean ||b||^2 is the
  actions' own power); the seed's A-network (512-512) and loss, trained on the precomputed codes (the same loss
  values as on the frames, see :meth:`~empbench_latent.model.LatentModel.losses_from_codes`) for 20,000 steps of
  batch 512 with a cosine learning-rate decay; 3,200 trajectories (80,000 transitions). Nothing in training can warp
  this embedding's metric, which is what inverts the CNN's landscape (GUIDE section 4). Measured during development
  (pendulum, seed 0, Spearman of A(z) with unit noise against the reference): d_z 32 without blur -0.03 (800
  trajectories, 10k steps); with blur and 1,600 trajectories +0.65; 3,200 trajectories +0.78; d_z 64 and a 512-512
  A-network with 1,600 trajectories +0.78 (committed over seeds 0-2 at 0061371: 0.795 +- 0.019); the same with 3,200
  trajectories (this preset) +0.846, 436 s of training and 127 s of collection on one loaded core. Committed rows
  (seeds 0-2 at 2fd239a, leaderboards/pendulum.md and double_tunnel.md): pendulum +0.844 +- 0.002, fit 450 +- 5 s;
  double_tunnel +0.504 +- 0.007, narrow tunnel 2.80 nats below open space 3.55; 17,700 states/s in those runs.
* ``learned`` (issue 15): a *learned* pixel encoder and decoder, trained end to end from the frames with the seed's
  loss plus a local-isometry term on the decoder (``iso_weight``: E_v (||J_dec v||^2 - c)^2 / c^2 over random unit v,
  :func:`~empbench_latent.model.isometry_penalty`), started at the PCA solution of the ``cpu-pca`` embedding
  (``encoder="pca-init"``: a linear projection plus a residual MLP that starts at zero, and the matching decoder;
  :class:`~empbench_latent.model.PCAInitEncoder`). The same 16x16 frames blurred 1 px, d_z = 64, b = the action
  sequence, the seed's A-network (512-512); no norm regulariser on z (the isometry term fixes the latent's scale,
  c = the PCA start's scale^2). 3,000 end-to-end steps of batch 256 (encoder and decoder at lr 1e-4, the rest 1e-3,
  cosine decay), then the encoder is frozen (``joint_steps``) and the A-network trains on its codes for the rest of
  the 20,000 steps (batch 512). Development runs and the committed rows: docs/latent.md.
* ``learned-smooth``: ``learned`` plus the Gram-smoothness term on frozen codes (``gram_smooth_weight`` 0.25:
  :func:`~empbench_latent.model.gram_roughness`, the change of A^T A over one control step along the data), which
  at weight 1 pulled the pendulum's peak next to upright on two seeds but cost 0.1 of Spearman (docs/latent.md).
* ``learned-smooth-6400``: ``learned-smooth`` on twice the data (6,400 trajectories, the step budget unchanged). The
  two directions that helped apart, combined: twice the data gave ``learned`` its best Spearman (0.870 +- 0.013)
  but left two seeds' peaks far from upright; the Gram term brought the peaks near upright at some cost in
  Spearman. Committed rows (seeds 0-2 at 47514f4): pendulum 0.853 +- 0.007 (0.847, 0.861, 0.852), argmax error 0,
  0.361, 0.283, fit 912-950 s two at a time; PPO swing-up with its reward alone: upright fraction 0.178, 1.0, 1.0.
  On an AMD EPYC (the same code): 0.848 +- 0.007, swing-up 0.0, 0.24, 0.37, so that result is fragile
  (docs/latent.md).
* ``learned-smooth-6400-g128``: ``learned-smooth-6400`` with the Gram term on the first 128 of each code batch's
  512 samples (``gram_batch``): the same loss estimated on a quarter of the rows, so a code step costs about 25%
  less. Committed rows (seeds 0-2, AMD EPYC): pendulum 0.848 +- 0.009, argmax error 0.0, 0.141, 0.361 (the first
  preset within 0.15 of upright rest on two seeds of three); fit 658 s on 2 threads. Its swing-up depends on PPO's
  seed as much as on the landscape (2 of 9 runs balance; docs/latent.md).
* ``learned-alphabet``: ``learned`` (the same training, to the bit), then a head nonlinear in the actions trained
  for 6,000 steps on the frozen codes, and E(s) = the capacity of its predictions over the scene's action alphabet
  with the same unit latent noise, by Blahut-Arimoto (``readout="alphabet"``, :mod:`empbench_latent.alphabet`).
  A channel linear in the actions measures the outcome's mean slope, which walls clip; the alphabet readout counts
  the distinguishable outcomes, as the reference does. Committed rows (AMD EPYC, 09cd220): tunnel 0.647 +- 0.021
  over seeds 0-2 (``learned``'s water-filling: 0.487 against the same reference), pendulum 0.445 and 0.394 (seeds 0,
  1; water-filling of the same model: 0.861, 0.857), where the head is the weak part (docs/latent.md).
  ``head_base="linear"`` makes the head a correction of the seed's A(z) b + c(z) (a development row, not a preset).
* ``learned-alphabet-18000``: ``learned-alphabet`` with the head trained three times as long (18,000 steps; the
  main training is still ``learned``'s, to the bit). Committed rows (AMD EPYC, 93b858f, seeds 0-2): tunnel 0.748 +-
  0.015, its maximum at the reference's highest value on every seed; pendulum 0.685 +- 0.053, where the head's
  held-out error fell from about 2.3% to 0.8% of the change variance but the rank stays below water-filling's
  (docs/latent.md). Evaluation: 1.2-1.6 states/s on the tunnel.
* ``tiny``: for tests, a few seconds.

Every preset stops on a fixed number of ``steps`` (deterministic under a seed on CPU at a fixed thread count);
``seconds`` is an optional wall-clock cap for experiments (machine-load dependent, off in every preset).
``threads``: when set, :meth:`LatentEstimator.fit` calls ``torch.set_num_threads(threads)`` (process-wide, and
left so for the evaluation that follows); ``None`` leaves torch's setting alone. The cpu presets use 1: on the
2-core development machine, with another process on the other core, 2 torch threads made a step ~30x slower.
``empbench run --threads N`` (``FitContext.threads``) overrides it for one fit, and collection then renders its frames
on N threads as well. On ``cpu-pca`` and the ``learned*`` presets the result is the same to the bit for any N (a test;
the whole ``learned-smooth-6400`` seed-0 fit gave the same landscape on 1 and 2 threads), so ``--threads 2`` on a
quiet machine is only faster (docs/performance.md). The CNN presets' convolutions round differently with another
thread count (``cpu`` differed from its 9th step on), so their results hold for one thread count.

Any preset field can be overridden for experiments: ``LatentEstimator(scene, preset="cpu", space="output")``.
``space="output"`` water-fills the channel seen through the decoder, J_dec(z0) A(z) (a pixel-space channel for
``latent``, a normalised-feature channel for ``latent-state``), which is invariant to the encoder's local scale;
the default ``"latent"`` is the seed's A(z) with unit noise.

The loss weights are the seed's (alpha_obs, alpha_act, alpha_lat, alpha_org, alpha_reg) = (100, 10, 1, 100, 1)
with squared L2 *norms* (sums over pixels), as in the seed's appendix.
"""

from __future__ import annotations

import dataclasses

from empbench.contract.estimator import preset_named


@dataclasses.dataclass(frozen=True)
class Preset:
    name: str
    # --- model
    pool: int = 2                                   # average-pool factor applied to the 64x64 frames
    encoder: str = "cnn"                            # pixels: "cnn" (the seed, learned) or "pca" (a fixed linear
                                                    # embedding fitted to the collected frames; see model.PCAEncoder)
    blur: float = 0.0                               # encoder="pca": Gaussian blur std (pooled pixels) before the PCA
    conv: tuple[int, ...] = (16, 32, 64)            # encoder conv widths (4x4, stride 2)
    seed_conv: bool = False                         # seed layout: no padding, z = flattened conv output
    d_z: int = 32
    d_b: int = 8
    act_enc: tuple[int, ...] = (64, 64)             # action-sequence encoder hidden widths
    action_code: str = "mlp"                        # b = MLP(a) (the seed), "linear" (b = W a + w0) or "identity"
                                                    # (b = the action sequence scaled to [-1, 1]; d_b = k * nu)
    act_dec: tuple[int, ...] = (64, 64)
    a_net: tuple[int, ...] = (128, 128)             # z -> A(z) hidden widths
    a_activation: str = "relu"                      # the A-network's hidden nonlinearity: "relu" (the seed; A(z)
                                                    # piecewise linear in z), or a smooth one: "silu", "tanh",
                                                    # "softplus"
    a_heads: int = 1                                # an ensemble of this many A-networks (own initialisations, the
                                                    # same batches; each trained on its own loss); the channel is
                                                    # their mean A(z) (and mean offset)
    state_hidden: tuple[int, ...] = (128, 128)      # state-observation encoder/decoder widths (obs=state)
    residual_hidden: tuple[int, ...] = (64,)        # encoder="pca-init": widths of the residual MLPs (zero start)
    offset: bool = True                             # z' = A(z) b + c(z) (False: the seed's z' = A(z) b)
    stop_grad_target: bool = True                   # detach enc(S_{t+k}) in the latent loss
    cov: str = "none"                               # residual covariance: "none" | "diag" | "full"
    whiten_rank: int | None = None                  # whiten only the top-r noise directions (None: all)
    # --- loss weights (seed appendix)
    alpha_obs: float = 100.0
    alpha_act: float = 10.0
    alpha_lat: float = 1.0
    alpha_org: float = 100.0
    alpha_reg: float = 1.0
    reg_z: bool = True                              # the seed's norm regulariser on z (off when the isometry term
                                                    # fixes the latent scale; the one on b stays)
    iso_weight: float = 0.0                         # decoder local-isometry penalty (0: off; model.isometry_penalty)
    iso_scale: float = 1.0                          # its target: J_dec^T J_dec = iso_scale * I
    gram_smooth_weight: float = 0.0                 # on frozen codes: weight of model.gram_roughness, the change of
                                                    # A^T A over one control step along the data (0: off)
    gram_batch: int | None = None                   # the Gram term on the first this-many samples of each code
                                                    # batch (their next codes; None: the whole batch): one more
                                                    # A-network forward on fewer rows
    posterior_std: float = 0.0                      # a stochastic encoder with a fixed posterior N(mu(x), std^2 I):
                                                    # in training the transition (and, end to end, the decoder)
                                                    # sees z_t = mu(x_t) + std * eps; targets and evaluation use
                                                    # the mean (0: deterministic, the seed)
    # --- channel used for the capacity
    power: str | float = "mean_b2"                  # "scene" (declared P), "mean_b2" (E||b||^2 over data) or a number
    noise: float = 1.0                              # latent noise variance (unit noise, the seed's choice)
    space: str = "latent"                           # water-fill A(z) ("latent"), J_dec A(z) ("output"), or "auto":
                                                    # "output" for pixels, "latent" for the state variant
    output_noise: float = 1.0                       # noise variance per output element when space="output"
    readout: str = "water-filling"                  # E(s) from water-filling on A(z) (the seed), or "alphabet": a
                                                    # head nonlinear in the actions, trained on the frozen codes
                                                    # after the seed's training, read out by Blahut-Arimoto over
                                                    # the scene's action alphabet (empbench_latent.alphabet)
    head_hidden: tuple[int, ...] = (512, 512)       # readout="alphabet": the head's hidden widths (SiLU)
    head_base: str = "identity"                     # what the head adds to: "identity" (z_t: the whole k-step
                                                    # change) or "linear" (the seed's frozen A(z) b + c(z), the
                                                    # head started at zero: a nonlinear correction of it)
    head_steps: int = 6_000                         # its training steps (Adam, cosine decay from head_lr)
    head_batch: int = 512
    head_lr: float = 1e-3
    alphabet_levels: int | None = None              # levels per actuator of the alphabet (None: the scene's, as the
                                                    # reference's)
    alphabet_tol: float = 1e-3                      # Blahut-Arimoto stopping gap (nats) of the readout
    # --- data
    n_trajectories: int = 400
    steps_per_trajectory: int = 25
    process_noise: float = 0.0                      # std in the normalised state space, added every step
    reset_low: tuple[float, ...] | None = None      # collection starts: uniform in [reset_low, reset_high] (raw
    reset_high: tuple[float, ...] | None = None     # state units) instead of the scene's reset box (None: the box's)
    heldout_fraction: float = 0.1
    # --- training
    batch_size: int = 32
    code_batch_size: int | None = None              # batch size once training runs on frozen codes (None: batch_size)
    lr: float = 1e-3
    encoder_lr: float | None = None                 # learning rate of the pixel encoder and decoder (None: lr)
    a_weight_decay: float = 0.0                     # decoupled weight decay on the A-network's weight matrices
                                                    # (AdamW's form: w <- w (1 - lr * wd) after each step; 0: off)
    lr_schedule: str = "constant"                   # "constant" or "cosine" (decays to 0 over ``steps``)
    steps: int = 9_000                              # the training budget: a fixed number of steps (deterministic)
    joint_steps: int | None = None                  # learned pixel encoder: train end to end for this many steps,
                                                    # then freeze the encoder and train the A-network on its codes
                                                    # for the rest of ``steps`` (None: end to end throughout)
    seconds: float | None = None                    # optional wall-clock cap (machine-dependent; None: steps only)
    threads: int | None = None                      # torch.set_num_threads during fit (None: leave torch's default)
    log_every: int = 10
    checkpoint_every: int = 500
    eval_chunk: int = 8192


PRESETS: dict[str, Preset] = {
    "paper": Preset(
        name="paper", pool=1, conv=(32, 64, 128, 256), seed_conv=True, d_z=1024, d_b=32,
        act_enc=(512, 512, 512), act_dec=(512, 512), a_net=(1024, 4096, 8192), state_hidden=(512, 512),
        offset=False, stop_grad_target=False, power="scene", n_trajectories=2000, steps_per_trajectory=50,
        batch_size=64, lr=1e-4, steps=100_000, seconds=None, checkpoint_every=2000),
    "cpu": Preset(name="cpu", steps=9_000, threads=1, space="auto"),
    "seed-cpu": Preset(name="seed-cpu", offset=False, stop_grad_target=False, power="scene", steps=9_000, threads=1),
    "cpu-whiten": Preset(name="cpu-whiten", d_z=4, cov="full", whiten_rank=2, process_noise=0.05, steps=9_000,
                         threads=1),
    "cpu-pca": Preset(name="cpu-pca", encoder="pca", pool=4, blur=1.0, d_z=64, action_code="identity", d_b=5,
                      a_net=(512, 512), n_trajectories=3200, batch_size=512, lr_schedule="cosine", steps=20_000,
                      threads=1, space="latent"),
    "learned": Preset(name="learned", encoder="pca-init", pool=4, blur=1.0, d_z=64, action_code="identity", d_b=5,
                      a_net=(512, 512), residual_hidden=(64,), reg_z=False, iso_weight=100.0, iso_scale=1.0,
                      n_trajectories=3200, batch_size=256, code_batch_size=512, lr=1e-3, encoder_lr=1e-4,
                      lr_schedule="cosine", steps=20_000, joint_steps=3_000, threads=1, space="latent"),
    "tiny": Preset(
        name="tiny", pool=4, conv=(4, 8), d_z=4, d_b=3, act_enc=(16,), act_dec=(16,), a_net=(16,),
        state_hidden=(16,), n_trajectories=12, steps_per_trajectory=8, batch_size=16, lr=3e-3, steps=20,
        seconds=None, log_every=5, checkpoint_every=10, eval_chunk=512),
}
PRESETS["learned-smooth"] = dataclasses.replace(PRESETS["learned"], name="learned-smooth", gram_smooth_weight=0.25)
PRESETS["learned-smooth-6400"] = dataclasses.replace(PRESETS["learned-smooth"], name="learned-smooth-6400",
                                                     n_trajectories=6400)
PRESETS["learned-smooth-6400-g128"] = dataclasses.replace(PRESETS["learned-smooth-6400"],
                                                          name="learned-smooth-6400-g128", gram_batch=128)
PRESETS["learned-alphabet"] = dataclasses.replace(PRESETS["learned"], name="learned-alphabet", readout="alphabet")
PRESETS["learned-alphabet-18000"] = dataclasses.replace(PRESETS["learned-alphabet"], name="learned-alphabet-18000",
                                                        head_steps=18_000)
# the default preset per observation: from pixels the fixed-embedding preset (the learned CNN's cpu preset ranks
# pendulum states at about -0.08; see docs/latent.md), from the state the seed's form
DEFAULT_PRESETS: dict[str, str] = {"pixels": "cpu-pca", "state": "cpu"}


def get_preset(name: str, **overrides: object) -> Preset:
    """The named preset with optional field overrides; an unknown name raises with suggestions."""
    return preset_named(PRESETS, name, "latent", **overrides)
