"""Presets of the latent water-filling estimator: its representation (an encoder and a trunk), model sizes, loss,
readout, data and training budget. Each preset's tier, purpose and measured fit cost are in :data:`INFO`; the
measurements behind them are in ``research/``.

Every preset stops on a fixed number of ``steps`` (deterministic under a seed on CPU at a fixed thread count);
``seconds`` is an optional wall-clock cap for experiments (machine-load dependent, off in every preset). ``threads``:
when set, the fit calls ``torch.set_num_threads(threads)`` (``empbench run --threads N`` overrides it). On a frozen
encoder (``cpu-pca`` and the ``learned*`` presets) the result is the same to the bit for any thread count; the CNN
presets' convolutions round differently with another thread count. Any field can be overridden for experiments:
``LatentEstimator(scene, preset="cpu-pca", steps=500)``. The loss weights are the paper's (alpha_obs, alpha_act,
alpha_lat, alpha_org, alpha_reg) = (100, 10, 1, 100, 1) with squared L2 *norms* (sums over pixels), as in its appendix.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from empbench.contract.estimator import preset_named
from empbench.contract.presets import PresetInfo


@dataclasses.dataclass(frozen=True)
class Preset:
    name: str
    # --- representation
    encoder: str | None = None                      # a registered encoder whose codes the model reads ("pca",
                                                    # "learned", "identity", a plugin's); None: the frames themselves
    trunk: str = "cnn"                              # the model's own encoder: "cnn" (the paper's, of the frames),
                                                    # "mlp" (of the encoder's codes) or "none" (the codes themselves)
    encoder_settings: dict[str, Any] | None = None  # None: the built-in encoder's settings from the fields below;
                                                    # else the encoder's defaults updated with these
    warm_start: bool = False                        # encoder="learned": the A-network continues the encoder's own
                                                    # joint training (its weights, optimizer and random streams)
    pool: int = 2                                   # average-pool factor of the 64x64 frames (cnn; learned, pca)
    blur: float = 0.0                               # Gaussian blur std (pooled pixels) of the frames
    conv: tuple[int, ...] = (16, 32, 64)            # trunk "cnn": conv widths (4x4, stride 2)
    seed_conv: bool = False                         # trunk "cnn": the paper's layout, no padding, z = flattened convs
    d_z: int = 32
    state_hidden: tuple[int, ...] = (128, 128)      # trunk "mlp": encoder and decoder widths
    residual_hidden: tuple[int, ...] = (64,)        # encoder "learned": widths of the residual MLPs (zero start)
    # --- action code and transition
    d_b: int = 8
    action_code: str = "mlp"                        # b = MLP(a) (the seed) or "identity" (b = the action sequence
                                                    # scaled to [-1, 1]; d_b = k * nu)
    act_enc: tuple[int, ...] = (64, 64)             # action-sequence encoder hidden widths
    act_dec: tuple[int, ...] = (64, 64)
    a_net: tuple[int, ...] = (128, 128)             # z -> A(z) hidden widths
    offset: bool = True                             # z' = A(z) b + c(z) (False: the paper's z' = A(z) b)
    stop_grad_target: bool = True                   # detach enc(S_{t+k}) in the latent loss
    # --- loss weights (seed appendix) and terms beyond it
    alpha_obs: float = 100.0
    alpha_act: float = 10.0
    alpha_lat: float = 1.0
    alpha_org: float = 100.0
    alpha_reg: float = 1.0
    reg_z: bool = True                              # the paper's norm regulariser on z (off where the isometry term
                                                    # fixes the latent's scale; the one on b stays)
    iso_weight: float = 0.0                         # decoder local-isometry penalty (model.isometry_penalty)
    iso_scale: float = 1.0                          # its target: J_dec^T J_dec = iso_scale * I (PCA start's units)
    gram_smooth_weight: float = 0.0                 # on frozen codes: the change of A^T A over one control step along
                                                    # the data (model.gram_roughness; 0: off)
    gram_batch: int | None = None                   # that term on the first this-many samples of each code batch
    # --- channel and readout
    power: str | float = "mean_b2"                  # "scene" (declared P), "mean_b2" (E||b||^2 over data) or a number
    noise: float = 1.0                              # latent noise VARIANCE (unit noise, the paper's choice)
    readout: str = "water-filling"                  # water-filling on A(z) (the seed), or "alphabet": a head
                                                    # nonlinear in the actions read out by Blahut-Arimoto over the
                                                    # scene's action alphabet (empbench_latent.alphabet)
    head: str = "k-step"                            # readout="alphabet": "k-step" (the whole sequence in one map) or
                                                    # "one-step" (one control step, composed over the k steps)
    head_hidden: tuple[int, ...] = (512, 512)       # readout="alphabet": the head's hidden widths (SiLU)
    head_steps: int = 6_000                         # its training steps (Adam, cosine decay from head_lr)
    head_batch: int = 512
    head_lr: float = 1e-3
    alphabet_levels: int | None = None              # levels per actuator (None: the scene's, as the reference's)
    readout_sequences: int | None = None            # hold each action for the fewest steps that keep the readout's
                                                    # alphabet within this many sequences (None: the scene's alphabet)
    alphabet_tol: float = 1e-3                      # Blahut-Arimoto stopping gap (nats) of the readout
    alphabet_value: str = "lower"                   # what the readout reports: "lower" (the certified lower bound) or
                                                    # "mc" (I(q) at Blahut-Arimoto's q by Monte Carlo, in the bracket)
    alphabet_mc_samples: int = 256                  # alphabet_value="mc": noise draws per input (one fixed draw)
    # --- data
    n_trajectories: int = 400
    steps_per_trajectory: int = 25
    heldout_fraction: float = 0.1
    # --- training
    batch_size: int = 32
    code_batch_size: int | None = None              # batch size on frozen codes (None: batch_size)
    lr: float = 1e-3
    encoder_lr: float | None = None                 # encoder "learned": its encoder and decoder's rate (None: lr)
    lr_schedule: str = "constant"                   # "constant" or "cosine" (decays to 0 over ``steps``)
    steps: int = 9_000                              # the training budget: a fixed number of steps (deterministic)
    joint_steps: int | None = None                  # encoder "learned": its end-to-end steps, of ``steps``
    seconds: float | None = None                    # optional wall-clock cap (machine-dependent; None: steps only)
    threads: int | None = None                      # torch.set_num_threads during fit (None: leave torch's default)
    log_every: int = 10
    checkpoint_every: int = 500
    eval_chunk: int = 8192


_LEARNED = Preset(
    name="learned", encoder="learned", trunk="none", warm_start=True, pool=4, blur=1.0, d_z=64,
    action_code="identity", d_b=5, a_net=(512, 512), residual_hidden=(64,), reg_z=False, iso_weight=100.0,
    iso_scale=1.0, n_trajectories=3200, batch_size=256, code_batch_size=512, lr=1e-3, encoder_lr=1e-4,
    lr_schedule="cosine", steps=20_000, joint_steps=3_000, threads=1)
_TINY = Preset(name="tiny", pool=4, conv=(4, 8), d_z=4, d_b=3, act_enc=(16,), act_dec=(16,), a_net=(16,),
               state_hidden=(16,), n_trajectories=12, steps_per_trajectory=8, batch_size=16, lr=3e-3, steps=20,
               log_every=5, checkpoint_every=10, eval_chunk=512)

# no A-network (steps=0): the fixed PCA codes, a one-step model of them composed over the horizon, and its end codes
# over the held alphabet read out by Blahut-Arimoto
_ROLLOUT = Preset(name="rollout", encoder="pca", trunk="none", pool=4, blur=1.0, d_z=64, action_code="identity", d_b=5,
                  a_net=(16,), readout="alphabet", head="one-step", head_hidden=(512, 512), head_steps=6_000,
                  head_batch=512, head_lr=1e-3, readout_sequences=64, n_trajectories=3200, steps=0, threads=1)

PRESETS: dict[str, Preset] = {
    "rollout": _ROLLOUT,
    # rollout's fit, read out with half the latent noise variance (the readout is the only place noise enters)
    "rollout-half-noise": dataclasses.replace(_ROLLOUT, name="rollout-half-noise", noise=0.5),
    # rollout's fit, read out as I(q) itself (Monte Carlo, 256 draws an input) instead of its lower bound
    "rollout-mc": dataclasses.replace(_ROLLOUT, name="rollout-mc", alphabet_value="mc"),
    # rollout with each control step's change affine in its action (empbench_latent.alphabet.ControlAffineHead)
    "rollout-affine": dataclasses.replace(_ROLLOUT, name="rollout-affine", head="control-affine"),
    "cpu-pca": Preset(name="cpu-pca", encoder="pca", trunk="none", pool=4, blur=1.0, d_z=64, action_code="identity",
                      d_b=5, a_net=(512, 512), n_trajectories=3200, batch_size=512, lr_schedule="cosine",
                      steps=20_000, threads=1),
    "learned": _LEARNED,
    "learned-smooth-6400": dataclasses.replace(_LEARNED, name="learned-smooth-6400", gram_smooth_weight=0.25,
                                               n_trajectories=6400),
    "learned-smooth-6400-g128": dataclasses.replace(_LEARNED, name="learned-smooth-6400-g128",
                                                    gram_smooth_weight=0.25, n_trajectories=6400, gram_batch=128),
    "paper": Preset(
        name="paper", pool=1, conv=(32, 64, 128, 256), seed_conv=True, d_z=1024, d_b=32, act_enc=(512, 512, 512),
        act_dec=(512, 512), a_net=(1024, 4096, 8192), offset=False, stop_grad_target=False, power="scene",
        n_trajectories=2000, steps_per_trajectory=50, batch_size=64, lr=1e-4, steps=100_000, checkpoint_every=2000),
    "tiny": _TINY,
}
# latent-state: the same model on the state's features (the identity encoder) with an MLP trunk
STATE_PRESETS: dict[str, Preset] = {
    "cpu": Preset(name="cpu", encoder="identity", trunk="mlp", steps=9_000, threads=1),
    "tiny": dataclasses.replace(_TINY, encoder="identity", trunk="mlp"),
}

_WATER = "gaussian"  # water-filling estimates a Gaussian channel (in the latent's own coordinates)
INFO: dict[str, PresetInfo] = {p.name: p for p in (
    PresetInfo("rollout", "recommended", "the default from pixels: a one-step model of fixed PCA codes, composed over "
               "the horizon and read out by Blahut-Arimoto over a held action alphabet (at most 64 sequences)",
               "834-1,298 s pendulum and tunnel beside 3-5 other jobs, about 580 CPU s (1 thread, AMD EPYC)",
               "alphabet"),
    PresetInfo("rollout-half-noise", "experimental", "rollout read out with half its latent noise variance (0.5): "
               "in a 3-seed probe it ranked the tunnel at 0.872 (rollout 0.808) and the pendulum at 0.868 (0.871); "
               "the variance was chosen against the reference on those two scenes", "as rollout's (the same fit)",
               "alphabet"),
    PresetInfo("rollout-mc", "experimental", "rollout read out as the information I(q) itself (Monte Carlo, 256 "
               "draws an input) instead of its certified lower bound, at rollout's unit noise: on rollout's fits it "
               "ranked the tunnel at 0.877 (rollout 0.808) and the pendulum at 0.861 (0.871); 3-12x slower to evaluate",
               "as rollout's (the same fit)", "alphabet"),
    PresetInfo("rollout-affine", "experimental", "rollout with each control step's change affine in its action, "
               "f(z) + G(z) a, as MuJoCo's actuators enter the dynamics: the pendulum's best pixel ranking (0.877; "
               "rollout 0.871 on the same CPU), but 0.598 in the tunnel, whose walls make a step non-affine",
               "563-605 s pendulum, 576-619 s tunnel (1 thread, AMD EPYC, two fits at a time)", "alphabet"),
    PresetInfo("cpu-pca", "recommended", "the paper's water-filling on a fixed PCA embedding of blurred frames (no "
               "learned metric to warp): the Gaussian channel from pixels, fast and steady on both scenes",
               "450 s pendulum, 478 s tunnel (1 thread, Intel Xeon)", _WATER),
    PresetInfo("learned-smooth-6400", "recommended", "water-filling's best pendulum ranking from pixels: a learned, "
               "isometry-pinned encoder, twice the data and a smoothness term on the channel",
               "929 s pendulum, 1,022 s tunnel (1 thread, Intel Xeon)", _WATER),
    PresetInfo("learned", "experimental", "a learned pixel encoder started at the PCA solution, its metric pinned by "
               "a decoder isometry term; the base of the learned-* presets",
               "1,133 s pendulum, 1,532 s tunnel (1 thread, Intel Xeon)", _WATER),
    PresetInfo("learned-smooth-6400-g128", "experimental", "learned-smooth-6400 with the smoothness term on a quarter "
               "of each batch: the pixel reward that balanced the swing-up in 9 of 9 PPO runs",
               "806 s pendulum (1 thread, AMD EPYC)", _WATER),
    PresetInfo("paper", "experimental", "the paper's layer sizes (d_z = 1024, a 300M-parameter A-network): for a GPU",
               "not measured on a CPU", _WATER),
    PresetInfo("tiny", "smoke-test", "seconds: checks that the pipeline runs; its numbers mean nothing", "", _WATER),
)}
STATE_INFO: dict[str, PresetInfo] = {p.name: p for p in (
    PresetInfo("cpu", "experimental", "the paper's model on the state's features with an MLP encoder",
               "34 s pendulum (1 thread, Intel Xeon)", _WATER),
    PresetInfo("tiny", "smoke-test", "seconds: checks that the pipeline runs; its numbers mean nothing", "", _WATER),
)}
DEFAULT_PRESETS: dict[str, str] = {"pixels": "rollout", "state": "cpu"}
# the preset fields that define the ``learned`` encoder's fit (everything its joint training reads): its settings,
# defaulting to the learned preset's (empbench_latent.learned)
LEARNED_FIELDS = ("pool", "blur", "d_z", "residual_hidden", "action_code", "a_net", "offset", "stop_grad_target",
                  "alpha_obs", "alpha_act", "alpha_lat", "alpha_org", "alpha_reg", "reg_z", "iso_weight", "iso_scale",
                  "n_trajectories", "steps_per_trajectory", "heldout_fraction", "batch_size", "lr", "encoder_lr",
                  "lr_schedule", "steps", "joint_steps", "log_every")
LEARNED_SETTINGS = {f: getattr(_LEARNED, f) for f in LEARNED_FIELDS}
TABLES = {"pixels": PRESETS, "state": STATE_PRESETS}


def get_preset(name: str, observation: str = "pixels", **overrides: Any) -> Preset:
    """The named preset of an observation's table with optional field overrides; an unknown name raises with
    suggestions."""
    return preset_named(TABLES[observation], name, "latent" if observation == "pixels" else "latent-state",
                        **overrides)
