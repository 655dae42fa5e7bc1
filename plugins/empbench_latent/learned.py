"""The ``learned`` encoder: a pixel encoder trained with the paper's loss and a decoder isometry term, then frozen.

Its fit is the first ``joint_steps`` of the ``learned`` preset's training: the whole latent model (an encoder
started at the PCA of the frames, :class:`~empbench_latent.model.PCAInitEncoder`, its decoder, the A-network)
trained end to end on random-policy trajectories, with the encoder and decoder at their own learning rate and the
cosine schedule of the preset's ``steps``. What it keeps: that model, its optimizer and its random streams, so that
the latent readout of a ``learned`` preset continues the same training on the frozen codes (``warm_start``), and any
other estimator reads only :meth:`LearnedCodes.encode`. Its settings are the latent preset fields of
:data:`~empbench_latent.presets.LEARNED_FIELDS`, defaulting to the ``learned`` preset's.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np
import torch

from empbench.contract.estimator import FitContext
from empbench.contract.scene import Scene
from empbench.learning.checkpoints import load_training_tensors, training_tensors
from empbench.learning.training import StepLoop, seeded_build
from empbench.sim.collect import Dataset, collect_shared
from empbench_latent.model import LatentModel, PCAInitDecoder, PCAInitEncoder
from empbench_latent.presets import PRESETS, Preset

PCA_FRAMES = 4096  # frames the PCA start is fitted to, evenly spaced over the training windows
# the frames of end-to-end training are pooled and blurred once, where they take at most this many bytes as float32
# (the learned preset's: about 0.5 GB)
PREPARED_FRAMES_BUDGET = 2 * 2**30


def preset_of(scene: Scene, settings: dict[str, Any]) -> Preset:
    """The latent preset the encoder trains: the ``learned`` preset with these settings (tuples restored from JSON)."""
    fixed: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in settings.items()}
    return dataclasses.replace(PRESETS["learned"], name="learned-encoder", readout="water-filling",
                               d_b=scene.action_dim, **fixed)


def frame_shape(scene: Scene) -> tuple[int, int, int]:
    from empbench.sim.envs import IMAGE_SIZE

    return IMAGE_SIZE, IMAGE_SIZE, 3 * scene.spec.frames


def model_for(scene: Scene, preset: Preset, *, trunk: str) -> LatentModel:
    spec = scene.spec
    shape = frame_shape(scene) if trunk in ("cnn", "pca-init") else (preset.d_z,)
    return LatentModel(preset, trunk=trunk, action_dim=scene.action_dim, action_low=spec.action_low,
                       action_high=spec.action_high, input_shape=shape)


def param_groups(model: LatentModel, preset: Preset) -> list[dict[str, Any]]:
    """One group, or two when the preset gives the pixel encoder and decoder their own ``encoder_lr`` (each group
    keeps its ``base_lr`` for the schedule). The alphabet head trains later, with its own optimizer."""
    head = {id(t) for t in model.alphabet_head.parameters()} if model.alphabet_head is not None else set()
    if preset.encoder_lr is None or model.trunk not in ("cnn", "pca-init"):
        return [{"params": [t for t in model.parameters() if id(t) not in head], "base_lr": preset.lr}]
    parts = [part for part in (model.encoder, model.decoder) if part is not None]
    own = {id(t) for part in parts for t in part.parameters()} | head
    return [{"params": [t for t in model.parameters() if id(t) not in own], "base_lr": preset.lr},
            {"params": [t for part in parts for t in part.parameters()], "lr": preset.encoder_lr,
             "base_lr": preset.encoder_lr}]


def train_split(data: Dataset, heldout_fraction: float) -> int:
    """How many of the data's trajectories train (the rest are held out, at least one)."""
    n_train = data.n_trajectories - max(1, int(round(heldout_fraction * data.n_trajectories)))
    if n_train < 1:
        raise ValueError(f"{data.n_trajectories} trajectories are too few to hold some out")
    return n_train


@torch.no_grad()
def prepared_frames(model: LatentModel, data: Dataset, chunk: int) -> np.ndarray | None:
    """(n, T+1, C, H/pool, W/pool) float32: :meth:`LatentModel.prep` of every collected frame, in chunks of the
    training batch size, the shape each batch is prepared in otherwise (so the inputs are the same floats); None
    where they would not fit :data:`PREPARED_FRAMES_BUDGET`."""
    assert data.frames is not None
    h, w, c = data.frames.shape[2:]
    n_frames = int(np.prod(data.frames.shape[:2]))
    if n_frames * c * (h // model.p.pool) * (w // model.p.pool) * 4 > PREPARED_FRAMES_BUDGET:
        return None
    frames = data.frames.reshape(-1, h, w, c)
    first = model.prep(torch.from_numpy(frames[:1]))
    out = np.empty((len(frames), *first.shape[1:]), dtype=np.float32)
    for s in range(0, len(frames), chunk):
        out[s:s + chunk] = model.prep(torch.from_numpy(frames[s:s + chunk])).numpy()
    return out.reshape(*data.frames.shape[:2], *out.shape[1:])


@torch.no_grad()
def prep_layout(model: LatentModel, data: Dataset) -> torch.memory_format:
    """The memory format of :meth:`LatentModel.prep`'s output for a batch of these frames: a convolution may pick
    another algorithm, and round otherwise, for another layout of the same floats (it did on AMD EPYC)."""
    assert data.frames is not None
    x = model.prep(torch.from_numpy(data.frames[0, :2]))
    channels_last = not x.is_contiguous() and x.is_contiguous(memory_format=torch.channels_last)
    return torch.channels_last if channels_last else torch.contiguous_format


class EndToEnd:
    """Training of a latent model on frames, end to end: each step a batch of windows drawn from ``rng``, its frames
    prepared once beforehand where they fit (:func:`prepared_frames`), else per batch."""

    def __init__(self, model: LatentModel, optimizer: torch.optim.Optimizer, data: Dataset, n_train: int, k: int,
                 rng: np.random.Generator, batch_size: int, *, pixels: bool) -> None:
        self.model, self.optimizer, self.rng, self.batch_size, self.pixels = model, optimizer, rng, batch_size, pixels
        self.prepared = prepared_frames(model, data, batch_size) if pixels else None
        source = dataclasses.replace(data, frames=self.prepared) if self.prepared is not None else data
        self.windows = source.windows(k, slice(0, n_train))
        self.layout = prep_layout(model, data) if self.prepared is not None else None
        self.loss_history: list[float] = []

    def step(self, step: int) -> dict[str, torch.Tensor]:
        m = self.model
        b = self.windows.sample(self.rng, self.batch_size, pixels=self.pixels)
        if self.pixels:
            x_t, x_tk = b["frames_t"], b["frames_tk"]
            if self.prepared is not None:
                x_t, x_tk = (x.contiguous(memory_format=self.layout) for x in (x_t, x_tk))
            else:
                x_t, x_tk = m.prep(x_t), m.prep(x_tk)
        else:
            x_t, x_tk = m.prep(b["states_t"]), m.prep(b["states_tk"])
        terms = m.losses(x_t, b["actions"], x_tk)
        return finish_step(m, self.optimizer, terms, step, self.loss_history)


def finish_step(model: LatentModel, optimizer: torch.optim.Optimizer, terms: dict[str, torch.Tensor], step: int,
                history: list[float]) -> dict[str, torch.Tensor]:
    """Backward, optimizer step, the running power E||b||^2, the step count and the loss history."""
    optimizer.zero_grad(set_to_none=True)
    terms["loss"].backward()
    optimizer.step()
    with torch.no_grad():
        m = min(step, 999) / (min(step, 999) + 1)
        model.b2_mean.mul_(m).add_((1 - m) * terms["b2"])
    model.steps_done.fill_(step + 1)
    history.append(float(terms["loss"].detach()))
    return terms


class LearnedCodes:
    """A fitted ``learned`` encoder: frames (n, H, W, C) uint8 -> codes (n, d_z) float32, from the frozen model's
    encoder. ``metric`` is the isometry's target c (J_dec^T J_dec = c I), the squared pixel length of a unit code
    step; :meth:`decode` maps codes to prepared frames."""

    def __init__(self, model: LatentModel, preset: Preset, training: dict[str, Any]) -> None:
        self.model, self.preset, self.training = model.eval(), preset, training
        self.code_dim = preset.d_z

    @property
    def metric(self) -> float:
        return self.model.iso_target()

    @torch.no_grad()
    def encode(self, observations: np.ndarray) -> np.ndarray:
        x = self.model.prep(torch.from_numpy(np.ascontiguousarray(observations)))
        return self.model.encode(x).numpy()

    @torch.no_grad()
    def prepare(self, frames: torch.Tensor) -> torch.Tensor:
        return self.model.prep(frames)

    @torch.no_grad()
    def decode(self, codes: torch.Tensor) -> torch.Tensor:
        return self.model.decode(codes)

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        tensors = self.training["tensors"]
        arrays = {k.replace("/", "|"): v.numpy() for k, v in tensors.items()}
        meta = {k: v for k, v in self.training.items() if k != "tensors"}
        return arrays, meta


def fit(scene: Scene, settings: dict[str, Any], seed: int, context: FitContext) -> LearnedCodes:
    """Train the encoder: the learned preset's first ``joint_steps`` steps (see module docstring)."""
    p = preset_of(scene, settings)
    model = seeded_build(seed, lambda: model_for(scene, p, trunk="pca-init"))
    optimizer = torch.optim.Adam(param_groups(model, p), lr=p.lr)
    rng = np.random.default_rng(seed)
    data = collect_shared(context, p.n_trajectories, p.steps_per_trajectory, pixels=True, seed=seed,
                          render_workers=context.threads or 1)
    n_train = train_split(data, p.heldout_fraction)
    k = scene.horizon
    train = data.windows(k, slice(0, n_train))
    idx = np.linspace(0, len(train) - 1, min(len(train), PCA_FRAMES)).astype(np.int64)
    assert isinstance(model.encoder, PCAInitEncoder) and isinstance(model.decoder, PCAInitDecoder)
    kept = model.encoder.fit(model.prep(train.gather(idx)["frames_t"]), model.decoder)
    e2e = EndToEnd(model, optimizer, data, n_train, k, rng, p.batch_size, pixels=True)
    model.train()
    assert p.joint_steps is not None
    loop = StepLoop(name=f"learned encoder {scene.name}", steps=p.joint_steps, schedule_steps=p.steps,
                    prefix="latent", optimizers=[optimizer], schedule=p.lr_schedule, log_every=p.log_every,
                    recorder=context.recorder, progress=context.progress,
                    shown=("loss", "obs", "act", "lat", "org"))
    loop.run(0, e2e.step)
    model.eval()
    tensors = training_tensors(model, {"opt": optimizer})
    training = {"tensors": tensors, "numpy_rng": json.dumps(rng.bit_generator.state),
                "loss_history": e2e.loss_history, "train_seconds": loop.elapsed, "pca_variance_kept": kept,
                "settings": settings}
    return LearnedCodes(model, p, training)


def load(scene: Scene, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> LearnedCodes:
    p = preset_of(scene, meta["settings"])
    model = model_for(scene, p, trunk="pca-init")
    tensors = {k.replace("|", "/"): torch.from_numpy(np.asarray(v)) for k, v in arrays.items()}
    load_training_tensors({k: v for k, v in tensors.items() if k.startswith("model/")}, model)
    return LearnedCodes(model, p, {**meta, "tensors": tensors})


def warm_start(codes: LearnedCodes, model: LatentModel, optimizer: torch.optim.Optimizer,
               rng: np.random.Generator) -> tuple[list[float], float]:
    """Continue the encoder's joint training in ``model`` (a readout's model of the same preset, which may add an
    alphabet head): its weights, optimizer state, numpy and torch random streams. Returns the loss history and the
    seconds the encoder trained."""
    tensors = codes.training["tensors"]
    state = {k.removeprefix("model/"): v for k, v in tensors.items() if k.startswith("model/")}
    missing, unexpected = model.load_state_dict(state, strict=False)
    if unexpected or any(not k.startswith("alphabet_head.") for k in missing):
        raise ValueError(f"the learned encoder's model does not match this preset's (missing {missing}, unexpected "
                         f"{unexpected}); warm_start needs the encoder's settings to be the preset's")
    load_training_tensors({k: v for k, v in tensors.items() if not k.startswith("model/")}, None,
                          {"opt": optimizer})
    rng.bit_generator.state = json.loads(codes.training["numpy_rng"])
    return list(codes.training["loss_history"]), float(codes.training["train_seconds"])
