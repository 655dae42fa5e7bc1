"""The contrastive estimator (InfoNCE, van den Oord et al. 2018; Poole et al. 2019): fit, evaluate, checkpoints.

Data (:func:`empbench.sim.collect.start_sets`): starts from the scene's own reset distribution and, from each, K action
sequences from a *fixed* source, uniform on the declared action box, executed in MuJoCo through the channel the
scene declares (Gaussian noise of std ``noise_std`` on the scaled end state). The data are collected once, before
training, and counted with ``context.count_transitions``. What the networks see of a start: the state's features
(cos/sin of angles, raw/scale otherwise) or, from pixels, the fixed PCA code of its rendered frames
(:class:`empbench.learning.nn.PCAEncoder`); of an end point: its displacement from the start in scaled coordinates, or
the displacement of its frames' code.

Training maximises the InfoNCE bound of :mod:`empbench_contrastive.model` with the other sequences from the same
start as negatives, a lower bound on I(a; s' | s) of the uniform source, <= log K for every critic.

Evaluation (a choice, recorded here and in docs/contrastive.md): the bound needs K rollouts from the state, which
an estimator without the simulator cannot run at a grid state. So the estimate at a grid state is the amortised
head c(s), regressed during training onto each training set's bound B(s), clipped to [0, log K] (the range of the
bound, and I >= 0). It reads only the observation of s: no rollouts, no grid state written, no transitions;
both estimators register ``needs_simulator=False``. :attr:`ContrastiveEstimator.report` holds, on fresh sets from
reset states drawn after training, the Monte Carlo bound (``heldout_bound_mc``) beside the amortised value at the
same starts (``heldout_bound_amortised``), and ``log_k``, the ceiling.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from empbench.contract.estimator import FitContext, NullRecorder, StateBatch
from empbench.contract.registry import with_encoder
from empbench.contract.scene import Scene
from empbench.learning.checkpoints import CheckpointMixin
from empbench.learning.training import StepLoop, device_for, seeded_build, use_threads
from empbench.sim.collect import start_sets
from empbench.sim.envs import evaluate_raw
from empbench_contrastive.model import ContrastiveModel, SetTensors, batch_step, set_bounds
from empbench_contrastive.presets import Preset, get_preset

CHECKPOINT = "contrastive_checkpoint.safetensors"
FORMAT_VERSION = "2"
ARCH_FIELDS = ("hidden", "d_critic", "critic", "critic_pixels", "pixel_encoder", "pool", "blur", "d_z")
DATA_SEED, HELDOUT_SEED = 1_000_003, 7_919  # offsets: each random stream its own

torch.set_flush_denormal(True)  # denormals slow CPU training (project guide, section 4)


class ContrastiveEstimator(CheckpointMixin):
    """Contrastive empowerment: E(s) = clip(c(s), 0, log K) in nats, c regressed on the InfoNCE bound.

    ``observation`` "pixels" (default) or "state"; ``encoder`` (pixels) replaces the preset's with its default
    settings. After :meth:`fit`, :attr:`report` holds the held-out bound and training statistics (for metrics.json),
    :attr:`bound_history` the mean training bound per step.
    """

    checkpoint_name, checkpoint_format, arch_fields = "contrastive", FORMAT_VERSION, ARCH_FIELDS

    def __init__(self, scene: Scene, *, preset: str | Preset = "cpu", seed: int = 0, device: str = "cpu",
                 observation: str = "pixels", encoder: str | None = None,
                 encoder_settings: dict[str, Any] | None = None, **overrides: Any) -> None:
        if observation not in ("pixels", "state"):
            raise ValueError(f"observation must be 'pixels' or 'state', got {observation!r}")
        self.scene = scene
        p = get_preset(preset, **overrides) if isinstance(preset, str) else preset
        self.preset = p = with_encoder(p, "pixel_encoder", encoder, encoder_settings)
        self.seed = int(seed)
        self.device = device_for(device)
        self.observation = observation
        self.report: dict[str, float] = {}
        self.bound_history: list[float] = []
        if observation == "pixels":
            from empbench.sim.envs import IMAGE_SIZE

            self.frame_shape: tuple[int, ...] = (IMAGE_SIZE, IMAGE_SIZE, 3 * scene.spec.frames)
        self.encoder: Any = None
        self.model: ContrastiveModel | None = None
        self.optimizer: torch.optim.Optimizer | None = None
        self.generator = torch.Generator(device="cpu")
        self.generator.manual_seed(self.seed)

    def encoder_settings(self) -> dict[str, Any]:
        """What the preset asks its encoder for: the ``pca`` encoder on reset-state frames from the preset's fields,
        the ``identity`` encoder of the state, or a plugin encoder's listed settings."""
        p = self.preset
        if self.observation == "pixels" and p.pixel_encoder == "pca" and p.encoder_settings is None:
            return {"d_z": p.d_z, "pool": p.pool, "blur": p.blur, "frames": p.pca_frames, "source": "resets"}
        return dict(p.encoder_settings or {}) if self.observation == "pixels" else {}

    def build(self, code_dim: int) -> ContrastiveModel:
        """The critic towers and head (and their optimizer) from the seed, for starts seen as ``code_dim`` codes."""
        spec, p = self.scene.spec, self.preset
        end_dim = code_dim if self.observation == "pixels" else self.scene.state_dim
        self.model = seeded_build(self.seed, lambda: ContrastiveModel(
            start_dim=code_dim, action_dim=self.scene.action_dim, end_dim=end_dim, hidden=p.hidden,
            d_critic=p.d_critic, action_low=spec.action_low, action_high=spec.action_high,
            critic=p.critic_pixels if self.observation == "pixels" else p.critic).to(self.device))
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=p.lr)
        return self.model

    # -------------------------------------------------------------------------------------------- info
    @property
    def per_start(self) -> int:
        """K, the sequences per start: the bound's ceiling is log K."""
        return self.preset.per_start_pixels if self.observation == "pixels" else self.preset.per_start

    @property
    def log_k(self) -> float:
        return math.log(self.per_start)

    @property
    def n_starts(self) -> int:
        return self.preset.starts_pixels if self.observation == "pixels" else self.preset.starts

    @property
    def n_parameters(self) -> int:
        return sum(q.numel() for q in self._model().parameters())

    def _model(self) -> ContrastiveModel:
        if self.model is None:
            raise ValueError("the estimator is not fitted: call fit (or load_checkpoint) first")
        return self.model

    # ------------------------------------------------------------------------------------ embeddings
    def _check_obs(self, obs: np.ndarray) -> None:
        want = self.frame_shape if self.observation == "pixels" else (self.scene.state_dim,)
        if obs.ndim != 1 + len(want) or tuple(obs.shape[1:]) != tuple(want):
            kind = "frames" if self.observation == "pixels" else "raw states"
            raise ValueError(f"contrastive[{self.observation}]: expected {kind} of shape (n, "
                             f"{', '.join(map(str, want))}), got {tuple(obs.shape)}")

    @torch.no_grad()
    def start_features(self, obs: np.ndarray) -> torch.Tensor:
        """Start observations (raw states (n, d), or uint8 frames (n, H, W, C)) -> the encoder's codes (n, d_s)
        float32."""
        self._check_obs(obs)
        return torch.from_numpy(self.encoder.encode(np.ascontiguousarray(obs))).to(self.device)

    def _frames(self, renderer: Any, raw: np.ndarray) -> torch.Tensor:
        """Render raw states in chunks and embed them (pixels): codes (n, d_z)."""
        out = []
        for s in range(0, len(raw), self.preset.render_chunk):
            out.append(self.start_features(renderer.render(raw[s:s + self.preset.render_chunk])))
        return torch.cat(out)

    def _sets(self, n: int, seed: int) -> tuple[SetTensors, int, int]:
        """``n`` start sets drawn with their own seed, embedded: (tensors, transitions, dropped sets)."""
        rng = np.random.default_rng(seed)
        raw = start_sets(self.scene, rng, n, self.per_start)
        m, k = len(raw), self.per_start
        a = torch.from_numpy(raw.actions.reshape(m, k, -1).astype(np.float32)).to(self.device)
        if self.observation == "pixels":
            from empbench.sim.envs import PixelRenderer

            with PixelRenderer(self.scene) as renderer:
                x = self._frames(renderer, raw.starts)
                y = self._frames(renderer, raw.ends.reshape(m * k, -1)).reshape(m, k, -1) - x[:, None]
        else:
            x = self.start_features(raw.starts)
            disp = self.scene.scaled(raw.ends) - self.scene.scaled(raw.starts)[:, None]
            y = torch.from_numpy(disp.astype(np.float32)).to(self.device)
        return SetTensors(x, a, y), raw.transitions, raw.dropped_unstable

    # --------------------------------------------------------------------------------------- training
    def fit(self, context: FitContext) -> None:
        """The encoder, the start sets, then the critic and the head for the preset's fixed number of steps."""
        from empbench.running.encoders import EncoderService

        p = self.preset
        use_threads(p.threads if context.threads is None else context.threads)
        name = p.pixel_encoder if self.observation == "pixels" else "identity"
        self.encoder = (context.encoders or EncoderService()).get(name, context, settings=self.encoder_settings(),
                                                                  observation=self.observation, seed=self.seed)
        model = self.build(int(self.encoder.code_dim))
        assert self.optimizer is not None
        ckpt = Path(context.work_dir) / CHECKPOINT if context.work_dir is not None else None
        train_seconds = 0.0
        if ckpt is not None and ckpt.is_file():
            meta = self.load_checkpoint(ckpt, optimizer=True)
            train_seconds = float(meta.get("train_seconds", 0.0))
            self.bound_history = [float(v) for v in meta.get("bound_history", "").split(",") if v]
        t0 = time.perf_counter()
        data, transitions, dropped = self._sets(self.n_starts, self.seed + DATA_SEED)
        if int(model.steps_done) == 0:
            model.set_end_scale(data.y, float(self.scene.spec.noise_std) if self.observation == "state" else 1e-3)
        collect_seconds = time.perf_counter() - t0
        recorder = context.recorder or NullRecorder()
        optimizer = self.optimizer

        def step(i: int) -> dict[str, float]:
            terms = batch_step(model, optimizer, data, batch_starts=p.batch_starts, generator=self.generator,
                               grad_clip=p.grad_clip)
            self.bound_history.append(terms["bound"])
            return {**terms, "log_k": self.log_k}

        loop = StepLoop(name=f"contrastive[{p.name}] {self.scene.name}", steps=p.steps, prefix="contrastive",
                        log_every=p.log_every, checkpoint_every=p.checkpoint_every, loss_key="bound",
                        save=None if ckpt is None else lambda s: self._save_training(ckpt, loop.elapsed),
                        recorder=recorder, progress=context.progress, elapsed=train_seconds,
                        shown=("bound", "log_k"))
        model.train()
        loop.run(int(model.steps_done), step)
        model.eval()
        train_seconds = loop.elapsed
        if ckpt is not None:
            self._save_training(ckpt, train_seconds)
        train_bound, _ = set_bounds(model, data)
        held, held_transitions, held_dropped = self._sets(p.heldout, self.seed + HELDOUT_SEED)
        bmc, bam = set_bounds(model, held)
        context.count_transitions(transitions + held_transitions)
        last = self.bound_history[-50:]
        self.report = {
            "log_k": self.log_k,
            "per_start": float(self.per_start),
            "train_starts": float(self.n_starts),
            "train_steps": float(int(model.steps_done)),
            "train_seconds": float(train_seconds),
            "collect_seconds": float(collect_seconds),
            "train_transitions": float(transitions),
            "dropped_unstable_sets": float(dropped + held_dropped),
            "n_parameters": float(self.n_parameters),
            "final_bound": float(np.mean(last)) if last else float("nan"),
            "train_set_bound": float(train_bound.mean()),
            "heldout_bound_mc": float(bmc.mean()),
            "heldout_bound_mc_sem": float(bmc.std(ddof=1) / math.sqrt(len(bmc))) if len(bmc) > 1 else 0.0,
            "heldout_bound_amortised": float(np.clip(bam, 0.0, self.log_k).mean()),
            "heldout_bound_max": float(bmc.max()),
            "heldout_starts": float(len(bmc)),
        }
        if hasattr(self.encoder, "variance_kept"):
            self.report["pca_variance_kept"] = float(self.encoder.variance_kept)

    # ------------------------------------------------------------------------------------- evaluation
    @torch.no_grad()
    def amortised(self, batch: StateBatch) -> np.ndarray:
        """c(s) per state of the batch, nats, unclipped."""
        model = self._model()
        model.eval()
        obs = batch.pixels if self.observation == "pixels" else batch.states
        self._check_obs(np.asarray(obs))
        out = np.empty(len(obs))
        with torch.inference_mode():
            for s in range(0, len(obs), self.preset.eval_chunk):
                c = model.value(self.start_features(obs[s:s + self.preset.eval_chunk]))
                out[s:s + len(c)] = c.double().cpu().numpy()
        return out

    def evaluate(self, batch: StateBatch) -> np.ndarray:
        """(n,) empowerment in nats: clip(c(s), 0, log K); no rollouts, no retraining."""
        c = np.nan_to_num(self.amortised(batch), nan=0.0, posinf=self.log_k, neginf=0.0)
        return np.clip(c, 0.0, self.log_k)

    def evaluate_states(self, raw_states: np.ndarray) -> np.ndarray:
        """Convenience for development: render (if pixels) and evaluate raw states."""
        return evaluate_raw(self, raw_states)

    # -------------------------------------------------------------------------------------- checkpoints
    def _extra_tensors(self) -> dict[str, torch.Tensor]:
        """The generator, and the encoder's own state so that a checkpoint loads without the encoder cache."""
        arrays, _ = self.encoder.state()
        return {"generator": self.generator.get_state(),
                **{f"encoder/{k}": torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}}

    def _save_training(self, path: Path, seconds: float) -> None:
        self.save_checkpoint(path, extra={"train_seconds": repr(seconds),
                                          "bound_history": ",".join(repr(b) for b in self.bound_history),
                                          "encoder": self.encoder_name,
                                          "encoder_meta": json.dumps(self.encoder.state()[1])})

    @property
    def encoder_name(self) -> str:
        return self.preset.pixel_encoder if self.observation == "pixels" else "identity"

    def _prepare_load(self, tensors: dict[str, Any], meta: dict[str, str]) -> None:
        """An unfitted estimator gets its encoder from the checkpoint, then its networks."""
        if self.model is None:
            self.encoder = self._encoder_from(self.encoder_name, tensors, meta)
            self.build(int(self.encoder.code_dim))

    def _load_extra(self, tensors: dict[str, Any], meta: dict[str, str], **options: Any) -> None:
        if "generator" in tensors:
            self.generator.set_state(tensors["generator"])
