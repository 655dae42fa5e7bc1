"""The latent water-filling estimator (Zhao, Tiomkin & Abbeel 2019): fit, evaluate, checkpoints, diagnostics."""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from empbench.contract.estimator import FitContext, NullRecorder, StateBatch
from empbench.contract.scene import Scene
from empbench.contract.spec import Box
from empbench.learning.checkpoints import CheckpointMixin
from empbench.maths.alphabets import action_alphabet, default_levels
from empbench.sim.envs import evaluate_raw
from empbench_latent.alphabet import READOUTS, alphabet_capacity, fit_head
from empbench_latent.evaluation import FusedPCAMap, channel_capacity
from empbench_latent.model import LatentModel, PCAEncoder, StateFeatures
from empbench_latent.presets import DEFAULT_PRESETS, Preset, get_preset

CHECKPOINT = "latent_checkpoint.safetensors"
# end-to-end training from pixels prepares (pools and blurs) every collected frame once, not once per batch,
# where the prepared float32 frames take at most this many bytes (the learned preset's: about 0.5 GB)
PREPARED_FRAMES_BUDGET = 2 * 2**30
FIGURE = "latent_predictions.png"
FORMAT_VERSION = "1"
# preset fields that fix the networks' shapes: a checkpoint loads only into a preset that agrees on them
ARCH_FIELDS = ("pool", "conv", "seed_conv", "d_z", "d_b", "act_enc", "act_dec", "a_net", "a_activation", "a_heads",
               "state_hidden", "offset", "cov", "action_code", "encoder", "blur", "readout", "head_hidden",
               "head_base")

torch.set_flush_denormal(True)  # denormals slowed CPU training 3x (GUIDE section 4)


class LatentEstimator(CheckpointMixin):
    """Latent empowerment: E(s) = Gaussian water-filling capacity of the learned A(z(s)) (nats), or with
    ``readout="alphabet"`` the Blahut-Arimoto capacity of a nonlinear head's predictions over the action alphabet
    (:mod:`empbench_latent.alphabet`).

    ``observation`` "pixels" (default, the seed) or "state"; ``preset`` defaults to that observation's entry in
    :data:`~empbench_latent.presets.DEFAULT_PRESETS`. After :meth:`fit`, :attr:`report` holds held-out
    prediction errors and training statistics (for metrics.json).
    """

    checkpoint_name, checkpoint_format, arch_fields = "latent", FORMAT_VERSION, ARCH_FIELDS

    def __init__(self, scene: Scene, *, preset: str | Preset | None = None, seed: int = 0, device: str = "cpu",
                 observation: str = "pixels", **overrides: Any) -> None:
        self.scene = scene
        if observation not in DEFAULT_PRESETS:
            raise ValueError(f"observation must be one of {sorted(DEFAULT_PRESETS)}; got {observation!r}")
        preset = DEFAULT_PRESETS[observation] if preset is None else preset
        self.preset = get_preset(preset, **overrides) if isinstance(preset, str) else preset
        if self.preset.action_code == "identity" and self.preset.d_b != scene.action_dim:
            # b is the (scaled) action sequence itself: its size is the scene's k * nu
            self.preset = dataclasses.replace(self.preset, d_b=scene.action_dim)
        if self.preset.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"lr_schedule must be 'constant' or 'cosine'; got {self.preset.lr_schedule!r}")
        if self.preset.joint_steps is not None and not 0 <= self.preset.joint_steps <= self.preset.steps:
            raise ValueError(f"joint_steps must be in [0, steps = {self.preset.steps}] (or None: end to end "
                             f"throughout); got {self.preset.joint_steps}")
        code_batch = self.preset.code_batch_size or self.preset.batch_size
        if self.preset.gram_batch is not None and not 1 <= self.preset.gram_batch <= code_batch:
            raise ValueError(f"gram_batch must be in [1, {code_batch}] (the code batch size), or None for the whole "
                             f"batch; got {self.preset.gram_batch}")
        if self.preset.readout not in READOUTS:
            raise ValueError(f"readout must be one of {', '.join(map(repr, READOUTS))}; got {self.preset.readout!r}")
        self.seed = int(seed)
        self.device = torch.device(device)
        self.observation = observation
        if self.preset.readout == "alphabet" and self.channel_space() != "latent":
            raise ValueError(f"readout='alphabet' reads the channel in latent space; preset {self.preset.name!r} asks "
                             f"for space={self.preset.space!r} (pass space='latent')")
        # the readout's alphabet, refused now (before any fitting) if it cannot be enumerated
        self.alphabet: np.ndarray | None = None
        if self.preset.readout == "alphabet":
            levels = self.preset.alphabet_levels or default_levels(scene)
            self.alphabet = action_alphabet(scene, levels).reshape(-1, scene.action_dim)
        self.report: dict[str, float] = {}
        self.loss_history: list[float] = []
        self.on_step: Any = None  # optional callable(step) run after every step (development hooks)
        torch.manual_seed(self.seed)
        spec = scene.spec
        obs_shape = None
        if observation == "pixels":
            from empbench.sim.envs import IMAGE_SIZE

            obs_shape = (IMAGE_SIZE, IMAGE_SIZE, 3 * spec.frames)
        self.model = LatentModel(self.preset, observation=observation, action_dim=scene.action_dim,
                                 action_low=spec.action_low, action_high=spec.action_high, obs_shape=obs_shape,
                                 state_features=StateFeatures(spec.state_scale, spec.state_wrap)).to(self.device)
        if observation == "state":
            self.model.features.scale = self.model.features.scale.to(self.device)
            self.model.features.wrap = self.model.features.wrap.to(self.device)
        self.optimizer = torch.optim.Adam(self._param_groups(), lr=self.preset.lr)
        self.obs_shape = obs_shape
        self._fused: FusedPCAMap | None = None  # the evaluation path's folded PCA embedding, built on first use

    def _param_groups(self) -> list[dict[str, Any]]:
        """One group, or two when the preset gives the pixel encoder and decoder their own ``encoder_lr`` (each
        group keeps its ``base_lr`` for the learning-rate schedule)."""
        p, m = self.preset, self.model
        # the alphabet head trains after the rest, with its own optimiser (empbench_latent.alphabet.fit_head)
        head = {id(t) for t in m.alphabet_head.parameters()} if m.alphabet_head is not None else set()
        if p.encoder_lr is None or self.observation != "pixels":
            return [{"params": [t for t in m.parameters() if id(t) not in head], "base_lr": p.lr}]
        own = {id(t) for part in (m.encoder, m.decoder) for t in part.parameters()} | head
        return [{"params": [t for t in m.parameters() if id(t) not in own], "base_lr": p.lr},
                {"params": [t for part in (m.encoder, m.decoder) for t in part.parameters()], "lr": p.encoder_lr,
                 "base_lr": p.encoder_lr}]

    # -------------------------------------------------------------------------------------------- info
    @property
    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.model.parameters())

    def power(self) -> float:
        P = self.preset.power
        if P == "scene":
            return float(self.scene.spec.power)
        if P == "mean_b2":
            return float(self.model.b2_mean)
        return float(P)

    # --------------------------------------------------------------------------------------- training
    def _batch(self, windows: Any, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        b = windows.sample(rng, self.preset.batch_size, device=self.device, pixels=self.observation == "pixels")
        if self.observation == "pixels":
            return b["frames_t"], b["actions"], b["frames_tk"]
        return b["states_t"], b["actions"], b["states_tk"]

    def fit(self, context: FitContext) -> None:
        from tqdm.auto import tqdm

        from empbench.sim.collect import collect

        p = self.preset
        threads = p.threads if context.threads is None else int(context.threads)
        if threads is not None:  # only when asked: never change global thread counts otherwise
            torch.set_num_threads(threads)
        torch.manual_seed(self.seed)
        rng = np.random.default_rng(self.seed)
        t0 = time.perf_counter()
        data = collect(self.scene, p.n_trajectories, p.steps_per_trajectory, seed=self.seed,
                       pixels=self.observation == "pixels", progress=context.progress,
                       process_noise=p.process_noise, reset=self._reset_box(), render_workers=threads or 1)
        context.count_transitions(data.transitions)
        collect_seconds = time.perf_counter() - t0
        n_hold = max(1, int(round(p.heldout_fraction * data.n_trajectories)))
        n_train = data.n_trajectories - n_hold
        if n_train < 1:
            raise ValueError(f"preset {p.name!r} collects too few trajectories to hold some out")
        k = self.scene.horizon
        train = data.windows(k, slice(0, n_train))
        held = data.windows(k, slice(n_train, None))
        self._heldout = held

        ckpt = Path(context.work_dir) / CHECKPOINT if context.work_dir is not None else None
        train_seconds = 0.0
        if ckpt is not None and ckpt.is_file():
            meta = self.load_checkpoint(ckpt, optimizer=True)
            rng.bit_generator.state = json.loads(meta["numpy_rng"])
            train_seconds = float(meta.get("train_seconds", 0.0))
            self.loss_history = json.loads(meta.get("loss_history", "[]"))
        pca_kept = self._fit_pca(train)
        step = int(self.model.steps_done)
        # the fixed PCA embedding is frozen from the start; a learned pixel encoder after its ``joint_steps``
        freeze_at = 0 if p.encoder == "pca" and self.observation == "pixels" else self._freeze_step()
        on_codes = False

        codes: np.ndarray | None = None  # (n, T+1, d_z + 1) once on codes: every frame's code, for the next step's

        def to_codes() -> Any:  # the encoder is fixed from here on: train on the codes of every frame, once
            nonlocal codes
            codes = self._frame_codes(data)
            coded = dataclasses.replace(data, states=codes, frames=None)
            return coded.windows(k, slice(0, n_train))

        if freeze_at is not None and step >= freeze_at:
            train, on_codes = to_codes(), True
        prepared = False  # whether train's frames are the network inputs already (prepared once, not per batch)
        if not on_codes and self._prepares_frames(data):
            train = dataclasses.replace(data, frames=self._prepared_frames(data)).windows(k, slice(0, n_train))
            prepared = True
            # the memory layout prep() hands the encoder (channels-last for pooled frames): a convolution may pick
            # another algorithm, and round otherwise, for another layout of the same floats (it did on AMD EPYC)
            layout = self._prep_layout(data)
        recorder = context.recorder or NullRecorder()
        self.model.train()
        start = time.perf_counter() - train_seconds
        bar = tqdm(total=p.steps, initial=step, desc=f"latent[{p.name}] {self.scene.name}", unit="step",
                   disable=not context.progress, leave=False)
        last_ckpt = step
        with bar:
            while step < p.steps and (p.seconds is None or time.perf_counter() - start < p.seconds):
                if p.lr_schedule == "cosine":
                    for group in self.optimizer.param_groups:
                        group["lr"] = group["base_lr"] * 0.5 * (1.0 + math.cos(math.pi * step / p.steps))
                if freeze_at is not None and not on_codes and step >= freeze_at:
                    train, on_codes = to_codes(), True
                if on_codes:
                    idx = rng.integers(0, len(train), size=p.code_batch_size or p.batch_size)  # Windows.sample's draw
                    b = train.gather(idx, device=self.device, pixels=False)
                    nxt = None  # the Gram-smoothness term's codes, one control step after each window's start
                    if p.gram_smooth_weight > 0 and codes is not None:
                        traj, when = train.index(idx[:p.gram_batch])  # None: the whole batch
                        nxt = torch.from_numpy(np.ascontiguousarray(codes[traj, when + 1])).to(self.device)
                    terms = self.model.losses_from_codes(b["states_t"], b["actions"], b["states_tk"], next_codes=nxt)
                else:
                    obs_t, actions, obs_tk = self._batch(train, rng)
                    if prepared:
                        obs_t, obs_tk = (x.contiguous(memory_format=layout) for x in (obs_t, obs_tk))
                    terms = (self.model.losses_from_inputs if prepared else self.model.losses)(obs_t, actions, obs_tk)
                self.optimizer.zero_grad(set_to_none=True)
                terms["loss"].backward()
                self.optimizer.step()
                if p.a_weight_decay > 0:
                    self._decay_a_network(p.a_weight_decay)
                with torch.no_grad():
                    m = min(step, 999) / (min(step, 999) + 1)
                    self.model.b2_mean.mul_(m).add_((1 - m) * terms["b2"])
                step += 1
                self.model.steps_done.fill_(step)
                loss = float(terms["loss"].detach())
                if not math.isfinite(loss):
                    raise FloatingPointError(f"latent[{p.name}]: the training loss became {loss} at step {step}")
                self.loss_history.append(loss)
                bar.update(1)
                if self.on_step is not None:
                    self.on_step(step)
                if step % p.log_every == 0 or step == p.steps:
                    vals = {name: float(v.detach()) for name, v in terms.items()}
                    recorder.log_scalars(step, {f"latent/{n}": v for n, v in vals.items()}, prefix="train")
                    bar.set_postfix({n: f"{vals[n]:.3g}" for n in ("loss", "obs", "act", "lat", "org")})
                if ckpt is not None and step - last_ckpt >= p.checkpoint_every:
                    self._save_training(ckpt, rng, time.perf_counter() - start)
                    last_ckpt = step
        train_seconds = time.perf_counter() - start
        head_report = {}
        if self.model.alphabet_head is not None:  # also after a ``seconds`` cap: evaluate needs a trained head
            if ckpt is not None:  # the seed's model is finished: keep it before the head trains
                self._save_training(ckpt, rng, train_seconds)
            head_report = self._fit_alphabet_head(data, n_train, codes, recorder)
        if ckpt is not None:
            self._save_training(ckpt, rng, train_seconds)
        self.model.eval()
        self.report = {
            "train_steps": float(step),
            "train_seconds": float(train_seconds),
            "collect_seconds": float(collect_seconds),
            "fit_threads": float(torch.get_num_threads()),
            "transitions": float(data.transitions),
            "dropped_unstable_trajectories": float(data.dropped_unstable),
            "n_parameters": float(self.n_parameters),
            "final_loss": float(np.mean(self.loss_history[-20:])) if self.loss_history else float("nan"),
            "power": self.power(),
            **({"pca_variance_kept": pca_kept} if pca_kept is not None else {}),
            **self.heldout_errors(held),
            **head_report,
        }
        try:
            img = self.prediction_figure(path=Path(context.work_dir) / FIGURE if context.work_dir else None)
            recorder.log_image("latent/predictions", img)
        except Exception as exc:  # a diagnostic must never sink a fit (e.g. no GL backend)
            self.report["figure_error"] = float("nan")
            context.extras.setdefault("latent_figure_error", repr(exc))

    def _fit_alphabet_head(self, data: Any, n_train: int, codes: np.ndarray | None, recorder: Any) -> dict[str, float]:
        """Train the alphabet readout's head on the frozen codes of the first ``n_train`` trajectories (skipped when a
        resumed checkpoint holds a trained one); its own random stream, so the seed's training is the same as
        without it. Returns report figures (time, held-out relative error of the k-step change)."""
        p, head = self.preset, self.model.alphabet_head
        assert head is not None
        z = self._data_codes(data, codes)  # (n, T+1, d_z)
        k = self.scene.horizon
        coded = dataclasses.replace(data, states=z, frames=None)

        def tuples(part: Any) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
            b = part.gather(np.arange(len(part)), device=self.device, pixels=False)
            z_t, a = b["states_t"].float(), self.model.scale_actions(b["actions"])
            with torch.no_grad():
                base = self.model.head_base(z_t, a)
            return z_t, a, b["states_tk"].float(), base

        start = time.perf_counter()
        out: dict[str, float] = {"alphabet_sequences": float(len(self.alphabet)) if self.alphabet is not None else 0.0}
        if int(head.steps_done) < p.head_steps:
            rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(1)[0])

            def log(step: int, loss: float) -> None:
                if step % p.log_every == 0 or step == p.head_steps:
                    recorder.log_scalars(p.steps + step, {"latent/alphabet_head": loss}, prefix="train")

            z_t, a, z_tk, base = tuples(coded.windows(k, slice(0, n_train)))
            with torch.enable_grad():
                losses = fit_head(head, z_t, a, z_tk, base=base, steps=p.head_steps, batch=p.head_batch,
                                  lr=p.head_lr, rng=rng, on_step=log)
            out["alphabet_head_final_loss"] = float(np.mean(losses[-20:]))
        out["alphabet_head_seconds"] = time.perf_counter() - start
        out["alphabet_head_heldout_rel_mse"] = head.relative_error(*tuples(coded.windows(k, slice(n_train, None))))
        return out

    @torch.no_grad()
    def _data_codes(self, data: Any, codes: np.ndarray | None = None) -> np.ndarray:
        """(n, T+1, d_z) float32 codes of every collected observation (the frames' codes when given)."""
        if self.observation == "pixels":
            full = self._frame_codes(data) if codes is None else codes
            return np.ascontiguousarray(full[..., :self.preset.d_z])
        states = data.states.reshape(-1, data.states.shape[-1])
        x = self.model.prep(torch.from_numpy(states).to(self.device))
        return self.model.encode(x).float().cpu().numpy().reshape(*data.states.shape[:2], -1)

    def _reset_box(self) -> Box | None:
        """The box collection starts from: the scene's, with the corners the preset overrides (None: the scene's)."""
        p, box = self.preset, self.scene.spec.reset
        if p.reset_low is None and p.reset_high is None:
            return None
        low = box.low if p.reset_low is None else np.asarray(p.reset_low, dtype=np.float64)
        high = box.high if p.reset_high is None else np.asarray(p.reset_high, dtype=np.float64)
        return Box(low, high)

    @torch.no_grad()
    def _decay_a_network(self, wd: float) -> None:
        """Decoupled weight decay (AdamW's form) on the A-network's weight matrices, at the current learning rate
        of the group that holds them (the first: the A-network never has the encoder's own rate)."""
        lr = float(self.optimizer.param_groups[0]["lr"])
        for name, w in self.model.a_net.named_parameters():
            if "weight" in name:  # nn.Linear's "<i>.weight", or HeadsMLP's "weights.<i>"; never a bias
                w.mul_(1.0 - lr * wd)

    def _fit_pca(self, train: Any, n_max: int = 4096) -> float | None:
        """Fit the fixed PCA embedding (``encoder="pca"``), or the PCA start of the learned ``"pca-init"`` encoder and
        decoder, to up to ``n_max`` training frames, evenly spaced (no random draws, so the training stream is the
        same with or without it). Skipped when a resumed checkpoint already carries it. Returns the fraction of the
        frames' variance kept (None for the CNN, the state variant and a resumed ``"pca-init"``)."""
        enc = self.model.encoder
        if self.observation != "pixels" or self.preset.encoder not in ("pca", "pca-init"):
            return None
        idx = np.linspace(0, len(train) - 1, min(len(train), n_max)).astype(np.int64)
        frames = train.gather(idx, device=self.device)["frames_t"]
        x = enc.prep(frames)
        # resumed: report what the stored embedding keeps of these frames
        if self.preset.encoder == "pca":
            return enc.variance_kept(x) if bool(enc.fitted) else enc.fit(x)
        # "pca-init": the start of a learned encoder; resumed, it has moved on and the figure no longer applies
        return None if bool(enc.fitted) else enc.fit(x, self.model.decoder)

    def _freeze_step(self) -> int | None:
        """The step at which a learned pixel encoder is frozen (``joint_steps``), or None (end to end throughout)."""
        p = self.preset
        return None if self.observation != "pixels" or p.joint_steps is None else int(p.joint_steps)

    def _prepares_frames(self, data: Any) -> bool:
        """Whether end-to-end training from pixels takes its inputs from :meth:`_prepared_frames` (every frame
        prepared once), not from preparing each batch: where they fit :data:`PREPARED_FRAMES_BUDGET`."""
        if self.observation != "pixels" or data.frames is None:
            return False
        n_frames = int(np.prod(data.frames.shape[:2]))
        h, w, c = data.frames.shape[2:]
        pool = self.preset.pool
        return n_frames * c * (h // pool) * (w // pool) * 4 <= PREPARED_FRAMES_BUDGET

    @torch.no_grad()
    def _prepared_frames(self, data: Any) -> np.ndarray:
        """(n, T+1, C, H/pool, W/pool) float32: :meth:`LatentModel.prep` of every collected frame, in chunks of the
        training batch size, the shape each batch is prepared in otherwise (so the inputs are the same floats)."""
        frames = data.frames.reshape(-1, *data.frames.shape[2:])
        chunk = self.preset.batch_size
        first = self.model.prep(torch.from_numpy(frames[:1]).to(self.device))
        out = np.empty((len(frames), *first.shape[1:]), dtype=np.float32)
        for s in range(0, len(frames), chunk):
            out[s:s + chunk] = self.model.prep(torch.from_numpy(frames[s:s + chunk]).to(self.device)).cpu().numpy()
        return out.reshape(*data.frames.shape[:2], *out.shape[1:])

    @torch.no_grad()
    def _prep_layout(self, data: Any) -> torch.memory_format:
        """The memory format of :meth:`LatentModel.prep`'s output for a batch of these frames."""
        x = self.model.prep(torch.from_numpy(data.frames[0, :2]).to(self.device))
        channels_last = not x.is_contiguous() and x.is_contiguous(memory_format=torch.channels_last)
        return torch.channels_last if channels_last else torch.contiguous_format

    @torch.no_grad()
    def _frame_codes(self, data: Any, chunk: int = 2048) -> np.ndarray:
        """(n, T+1, d_z + 1) float32 :meth:`LatentModel.codes` of every collected frame."""
        frames = data.frames.reshape(-1, *data.frames.shape[2:])
        out = np.empty((len(frames), self.preset.d_z + 1), dtype=np.float32)
        for s in range(0, len(frames), chunk):
            out[s:s + chunk] = self.model.codes(torch.from_numpy(frames[s:s + chunk]).to(self.device)).cpu().numpy()
        return out.reshape(*data.frames.shape[:2], -1)

    # ------------------------------------------------------------------------------------- evaluation
    @torch.no_grad()
    def heldout_errors(self, held: Any, *, n_max: int = 2048) -> dict[str, float]:
        """Prediction errors on held-out tuples: latent MSE (per component, and relative to the latent's variance)
        and image MSE (per pixel, [0, 1] units) of the decoded prediction dec(A(z_t) b (+ c)) against S_{t+k}."""
        self.model.eval()
        n = min(len(held), n_max)
        idx = np.linspace(0, len(held) - 1, n).astype(np.int64)
        lat, img, rec, zs = [], [], [], []
        for chunk in np.array_split(idx, max(1, n // 512)):
            b = held.gather(chunk, device=self.device, pixels=self.observation == "pixels")
            o_t, o_tk = (b["frames_t"], b["frames_tk"]) if self.observation == "pixels" else (b["states_t"],
                                                                                              b["states_tk"])
            x_t, x_tk = self.model.prep(o_t), self.model.prep(o_tk)
            z_t, z_tk = self.model.encode(x_t), self.model.encode(x_tk)
            A, c, _ = self.model.transition(z_t)
            pred = self.model.predict(A, self.model.encode_actions(b["actions"]), c)
            lat.append((z_tk - pred).pow(2).mean(1))
            img.append((self.model.decode(pred) - x_tk).pow(2).flatten(1).mean(1))
            rec.append((self.model.decode(z_t) - x_t).pow(2).flatten(1).mean(1))
            zs.append(z_tk)
        z = torch.cat(zs)
        lat_mse = float(torch.cat(lat).mean())
        key = "image" if self.observation == "pixels" else "state"
        return {
            "heldout_latent_mse": lat_mse,
            "heldout_latent_rel_mse": lat_mse / max(float(z.var(0).mean()), 1e-12),
            f"heldout_{key}_mse": float(torch.cat(img).mean()),
            f"heldout_{key}_recon_mse": float(torch.cat(rec).mean()),
        }

    def evaluate(self, batch: StateBatch, *, space: str | None = None) -> np.ndarray:
        """(n,) empowerment in nats: water-filling on A(z(s)) with the preset's power and noise.

        Runs under ``torch.inference_mode`` in chunks of ``preset.eval_chunk``. A fitted PCA encoder read in latent
        space without a learned covariance goes through :class:`~empbench_latent.evaluation.FusedPCAMap` (the
        same z, from one matrix product); every other preset through the model's own ``channel``."""
        self.model.eval()
        obs = batch.pixels if self.observation == "pixels" else batch.states
        if self.model.alphabet_head is not None:
            return self.alphabet_bounds(obs)[0]
        n = len(obs)
        out = np.empty(n)
        space = self.channel_space(space)
        P = self.power()
        N = self.preset.output_noise if space == "output" else self.preset.noise
        fused = self.fused_pca_map() if space == "latent" and self.preset.cov == "none" else None
        step = self.preset.eval_chunk
        with torch.inference_mode():
            for s in range(0, n, step):
                chunk = np.ascontiguousarray(obs[s:s + step])
                if fused is not None:
                    A = self.model.transition(fused(chunk))[0]
                else:
                    x = torch.from_numpy(chunk).to(self.device)
                    A = self.model.channel(self.model.prep(x), space=space)
                out[s:s + len(A)] = channel_capacity(A.cpu(), P, N)
        return np.maximum(np.nan_to_num(out, nan=0.0, posinf=0.0), 0.0)

    def alphabet_bounds(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """readout="alphabet": certified (lower, upper) capacity bounds (nats) of the head's predictions over the
        action alphabet, for observations (frames or raw states); ``evaluate`` returns the lower one."""
        head = self.model.alphabet_head
        if head is None or self.alphabet is None:
            raise ValueError(f"preset {self.preset.name!r} has readout={self.preset.readout!r}, not 'alphabet'")
        if int(head.steps_done) == 0:
            raise ValueError("the alphabet head is untrained: fit the estimator (or load its checkpoint) first")
        alphabet = self.model.scale_actions(torch.from_numpy(self.alphabet.astype(np.float32)).to(self.device))
        lower, upper = np.empty(len(obs)), np.empty(len(obs))
        step = self.preset.eval_chunk
        with torch.inference_mode():
            for s in range(0, len(obs), step):
                x = self.model.prep(torch.from_numpy(np.ascontiguousarray(obs[s:s + step])).to(self.device))
                lo, hi = alphabet_capacity(self.model.alphabet_prediction, self.model.encode(x).float(), alphabet,
                                           self.preset.noise, tol=self.preset.alphabet_tol)
                lower[s:s + len(lo)], upper[s:s + len(hi)] = lo, hi
        return lower, upper

    def channel_space(self, space: str | None = None) -> str:
        """The space ``evaluate`` water-fills in: ``space``, else the preset's; ``"auto"`` (the cpu preset) is the
        decoder's output space for pixels and A(z) for the state variant."""
        space = space or self.preset.space
        if space == "auto":
            return "output" if self.observation == "pixels" else "latent"
        return space

    def fused_pca_map(self) -> FusedPCAMap | None:
        """The folded PCA embedding for frames on the CPU (None for other encoders, or before the PCA fit)."""
        enc = getattr(self.model, "encoder", None)
        if (self.observation != "pixels" or not isinstance(enc, PCAEncoder) or not bool(enc.fitted)
                or self.device.type != "cpu"):
            return None
        if self._fused is None:
            self._fused = FusedPCAMap(enc, self.obs_shape)
        self._fused.refresh()
        return self._fused

    def evaluate_states(self, raw_states: np.ndarray, **kwargs: Any) -> np.ndarray:
        """Convenience for development: render (if pixels) and evaluate raw states.

        (Not called ``landscape``: that name is the optional member of
        :class:`empbench.contract.estimator.ScoresItself`, which the runner treats as an estimator scoring itself from
        its own grid landscape.)"""
        return evaluate_raw(self, raw_states, **kwargs)

    # -------------------------------------------------------------------------------------- diagnostics
    @torch.no_grad()
    def prediction_figure(self, start: np.ndarray | None = None, action_sequences: np.ndarray | None = None, *,
                          path: str | Path | None = None) -> np.ndarray:
        """Seed Fig. 3: from one start, three action sequences; decoded latent predictions beside the true frames
        at t+k. Returns an RGB uint8 image (and writes a PNG to ``path`` if given)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from empbench.sim.envs import PixelRenderer

        scene, k, nu = self.scene, self.scene.horizon, self.scene.nu
        spec = scene.spec
        if start is None:
            start = np.array(spec.start, dtype=np.float64)
            if scene.name == "pendulum" or "pendulum" in scene.name:
                start = np.array([0.5, 0.0])  # slightly off upright: gravity, torque and drift all show
        if action_sequences is None:
            lo, hi = spec.action_low, spec.action_high
            action_sequences = np.stack([np.broadcast_to(v, (k, nu)) for v in (lo, (lo + hi) / 2, hi)])
        action_sequences = np.asarray(action_sequences, dtype=np.float64).reshape(-1, k, nu)
        m = len(action_sequences)
        finals = scene.rollout(np.repeat(start[None], m, 0), action_sequences)
        with PixelRenderer(scene) as r:
            px_start = r.render(start[None])
            px_true = r.render(finals)
        self.model.eval()
        if self.observation == "pixels":
            x0 = self.model.prep(torch.from_numpy(px_start).to(self.device))
            x_true = self.model.prep(torch.from_numpy(px_true).to(self.device))
        else:
            x0 = self.model.prep(torch.from_numpy(start[None]).to(self.device))
        z0 = self.model.encode(x0).repeat(m, 1)
        A, c, _ = self.model.transition(z0)
        acts = torch.from_numpy(action_sequences.reshape(m, -1).astype(np.float32)).to(self.device)
        pred = self.model.decode(self.model.predict(A, self.model.encode_actions(acts), c))
        if self.observation == "pixels":
            pred_img = pred[:, -3:].permute(0, 2, 3, 1).cpu().numpy()
            true_img = x_true[:, -3:].permute(0, 2, 3, 1).cpu().numpy()
        else:  # decode to a state and render it
            with PixelRenderer(scene) as r:
                pred_img = r.render(self.model.features.inverse(pred).double().cpu().numpy())[..., -3:] / 255.0
            true_img = px_true[..., -3:] / 255.0
        fig, axes = plt.subplots(2, m + 1, figsize=(2.2 * (m + 1), 4.6), dpi=80)
        axes[0, 0].imshow(px_start[0, ..., -3:])
        axes[0, 0].set_title("S_t")
        axes[1, 0].axis("off")
        for j in range(m):
            label = np.array2string(action_sequences[j, :, 0] if nu == 1 else action_sequences[j, 0], precision=1)
            axes[0, j + 1].imshow(np.clip(true_img[j], 0, 1))
            axes[0, j + 1].set_title(f"true S_t+k\na={label}", fontsize=8)
            axes[1, j + 1].imshow(np.clip(pred_img[j], 0, 1))
            axes[1, j + 1].set_title("dec(A(z)b)", fontsize=8)
        for ax in axes.ravel():
            ax.set_xticks([])
            ax.set_yticks([])
        fig.suptitle(f"latent predictions, {scene.name}, k={k}", fontsize=9)
        fig.tight_layout()
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        if path is not None:
            import io

            from empbench.base.atomic import write_bytes

            buf = io.BytesIO()
            fig.savefig(buf, format="png")
            write_bytes(path, buf.getvalue())
        plt.close(fig)
        return img

    # -------------------------------------------------------------------------------------- checkpoints
    def _save_training(self, path: Path, rng: np.random.Generator, seconds: float) -> None:
        self.save_checkpoint(path, extra={"numpy_rng": json.dumps(rng.bit_generator.state),
                                          "train_seconds": repr(seconds),
                                          "loss_history": json.dumps(self.loss_history)})

