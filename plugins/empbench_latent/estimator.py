"""The latent water-filling estimator (Zhao, Tiomkin & Abbeel 2019): fit, evaluate, checkpoints, diagnostics.

A fit: the representation (a frozen encoder's codes from ``context.encoders``, or the paper's own CNN trained end to
end), random-policy trajectories (:func:`empbench.sim.collect.collect_shared`, the same data set as the encoder's
when they ask for the same), the model trained on them for the preset's steps through
:class:`empbench.learning.training.StepLoop`, and for ``readout="alphabet"`` the head after it.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from empbench.contract.estimator import FitContext, NullRecorder, StateBatch
from empbench.contract.registry import with_encoder
from empbench.contract.scene import Scene
from empbench.learning.checkpoints import CheckpointMixin
from empbench.learning.training import StepLoop, check_schedule, device_for, seeded_build, use_threads
from empbench.maths.alphabets import default_levels
from empbench.sim.collect import Dataset, collect_shared
from empbench_latent import learned
from empbench_latent.alphabet import (
    HEADS,
    READOUTS,
    VALUES,
    alphabet_capacity,
    alphabet_information,
    fit_head,
    readout_alphabet,
)
from empbench_latent.evaluation import FusedPCAMap, channel_capacity
from empbench_latent.model import LatentModel
from empbench_latent.presets import DEFAULT_PRESETS, LEARNED_FIELDS, Preset, get_preset

CHECKPOINT = "latent_checkpoint.safetensors"
FIGURE = "latent_predictions.png"
FORMAT_VERSION = "2"
CODE_CHUNK = 2048  # frames encoded at once into training codes
# preset fields that fix the networks' shapes: a checkpoint loads only into a preset that agrees on them
ARCH_FIELDS = ("encoder", "trunk", "pool", "blur", "conv", "seed_conv", "d_z", "d_b", "state_hidden",
               "residual_hidden", "action_code", "act_enc", "act_dec", "a_net", "offset", "readout", "head",
               "head_hidden")
PCA_FRAMES = learned.PCA_FRAMES

torch.set_flush_denormal(True)  # denormals slowed CPU training 3x (project guide, section 4)


class LatentEstimator(CheckpointMixin):
    """Latent empowerment: E(s) = Gaussian water-filling capacity of the learned A(z(s)) (nats), or with
    ``readout="alphabet"`` the Blahut-Arimoto capacity of a nonlinear head's predictions over the action alphabet
    (:mod:`empbench_latent.alphabet`).

    ``observation`` "pixels" (default, the seed) or "state"; ``preset`` defaults to that observation's entry in
    :data:`~empbench_latent.presets.DEFAULT_PRESETS`; ``encoder`` replaces the preset's (with its default settings).
    After :meth:`fit`, :attr:`report` holds held-out prediction errors and training statistics (for metrics.json).
    """

    checkpoint_name, checkpoint_format, arch_fields = "latent", FORMAT_VERSION, ARCH_FIELDS

    def __init__(self, scene: Scene, *, preset: str | Preset | None = None, seed: int = 0, device: str = "cpu",
                 observation: str = "pixels", encoder: str | None = None,
                 encoder_settings: dict[str, Any] | None = None, **overrides: Any) -> None:
        if observation not in DEFAULT_PRESETS:
            raise ValueError(f"observation must be one of {sorted(DEFAULT_PRESETS)}; got {observation!r}")
        self.scene, self.seed, self.observation = scene, int(seed), observation
        p = preset if isinstance(preset, Preset) else get_preset(preset or DEFAULT_PRESETS[observation], observation,
                                                                  **overrides)
        p = with_encoder(p, "encoder", encoder, encoder_settings, warm_start=False,
                         trunk="none" if p.trunk == "cnn" else p.trunk)
        if p.action_code == "identity" and p.d_b != scene.action_dim:  # b is the (scaled) action sequence itself
            p = dataclasses.replace(p, d_b=scene.action_dim)
        self.preset = p
        _check(p, observation)
        self.device = device_for(device)
        # the readout's alphabet, refused now (before any fitting) if it cannot be enumerated
        self.alphabet: np.ndarray | None = None
        if p.readout == "alphabet":
            self.alphabet = readout_alphabet(scene, p.alphabet_levels or default_levels(scene), p.readout_sequences)
        self.report: dict[str, float] = {}
        self.loss_history: list[float] = []
        self.encoder: Any = None  # the frozen encoder's codes (None for the paper's CNN)
        self.model: LatentModel | None = None
        self.optimizer: torch.optim.Optimizer | None = None
        self._fused: FusedPCAMap | None = None

    # -------------------------------------------------------------------------------------------- parts
    @property
    def trunk(self) -> str:
        """The model's own encoder: the learned encoder's whole model where the preset continues its training."""
        return "pca-init" if self.preset.warm_start else self.preset.trunk

    def encoder_settings(self) -> dict[str, Any]:
        """The settings the preset asks its encoder for: where it names none, the ``pca`` and ``learned`` encoders'
        from the preset's own fields (so the encoder sees the preset's data); else the preset's list."""
        p = self.preset
        if p.encoder_settings is not None:
            return dict(p.encoder_settings)
        if p.encoder == "pca":
            return {"d_z": p.d_z, "pool": p.pool, "blur": p.blur, "frames": PCA_FRAMES, "source": "trajectories",
                    "trajectories": p.n_trajectories, "steps": p.steps_per_trajectory,
                    "heldout_fraction": p.heldout_fraction}
        if p.encoder == "learned":
            return {f: getattr(p, f) for f in LEARNED_FIELDS}
        return {}

    def build(self, code_dim: int | None = None) -> LatentModel:
        """The model (and its optimizer) from the seed; ``code_dim``: the width of the encoder's codes."""
        p, scene, trunk = self.preset, self.scene, self.trunk
        if trunk == "none" and code_dim is not None and code_dim != p.d_z:
            raise ValueError(f"encoder {p.encoder!r} gives {code_dim}-dimensional codes and preset {p.name!r} reads "
                             f"them as z (d_z = {p.d_z}); pass d_z={code_dim}, or a trunk that maps codes to z")
        spec = scene.spec
        shape = learned.frame_shape(scene) if trunk in ("cnn", "pca-init") else (code_dim or p.d_z,)
        model = seeded_build(self.seed, lambda: LatentModel(p, trunk=trunk, action_dim=scene.action_dim,
                                                            action_low=spec.action_low, action_high=spec.action_high,
                                                            input_shape=shape).to(self.device))
        self.model = model
        self.optimizer = torch.optim.Adam(learned.param_groups(model, p), lr=p.lr)
        return model

    def power(self) -> float:
        P = self.preset.power
        if P == "scene":
            return float(self.scene.spec.power)
        if P == "mean_b2":
            assert self.model is not None
            return float(self.model.b2_mean)
        return float(P)

    @property
    def n_parameters(self) -> int:
        return sum(t.numel() for t in self._model().parameters())

    def _model(self) -> LatentModel:
        if self.model is None:
            raise ValueError("the estimator is not fitted: call fit (or load_checkpoint) first")
        return self.model

    # --------------------------------------------------------------------------------------- training
    def fit(self, context: FitContext) -> None:
        p, scene = self.preset, self.scene
        threads = p.threads if context.threads is None else int(context.threads)
        use_threads(threads)
        if p.encoder is not None:
            from empbench.running.encoders import EncoderService

            source = context.encoders or EncoderService()
            self.encoder = source.get(p.encoder, context, settings=self.encoder_settings(),
                                      observation=self.observation, seed=self.seed)
        model = self.build(getattr(self.encoder, "code_dim", None))
        assert self.optimizer is not None
        rng = np.random.default_rng(self.seed)
        data = collect_shared(context, p.n_trajectories, p.steps_per_trajectory, pixels=self.observation == "pixels",
                              seed=self.seed, render_workers=threads or 1)
        n_train = learned.train_split(data, p.heldout_fraction)
        k = scene.horizon
        ckpt = Path(context.work_dir) / CHECKPOINT if context.work_dir is not None else None
        elapsed = 0.0
        if ckpt is not None and ckpt.is_file():
            meta = self.load_checkpoint(ckpt, optimizer=True)
            rng.bit_generator.state = json.loads(meta["numpy_rng"])
            elapsed = float(meta.get("train_seconds", 0.0))
            self.loss_history = json.loads(meta.get("loss_history", "[]"))
        elif p.warm_start:
            if not isinstance(self.encoder, learned.LearnedCodes):
                raise ValueError(f"preset {p.name!r} continues the learned encoder's training (warm_start); its "
                                 f"encoder {p.encoder!r} has none to continue")
            self.loss_history, elapsed = learned.warm_start(self.encoder, model, self.optimizer, rng)
        codes = None if self.trunk == "cnn" else self.data_codes(data)
        if self.trunk in ("cnn", "mlp"):  # the model's own encoder, trained end to end
            source_data = data if codes is None else dataclasses.replace(data, states=codes, frames=None)
            e2e = learned.EndToEnd(model, self.optimizer, source_data, n_train, k, rng, p.batch_size,
                                   pixels=self.trunk == "cnn")
            e2e.loss_history = self.loss_history
            step_fn = e2e.step
        else:  # on a frozen encoder's codes
            assert codes is not None
            step_fn = self._code_steps(codes, data, n_train, rng)
        recorder = context.recorder or NullRecorder()
        model.train()
        loop = StepLoop(name=f"latent[{p.name}] {scene.name}", steps=p.steps, prefix="latent",
                        optimizers=[self.optimizer], schedule=p.lr_schedule, log_every=p.log_every,
                        checkpoint_every=p.checkpoint_every,
                        save=None if ckpt is None else lambda step: self._save_training(ckpt, rng, loop.elapsed),
                        recorder=recorder, progress=context.progress, seconds=p.seconds, elapsed=elapsed,
                        shown=("loss", "obs", "act", "lat", "org"))
        step = loop.run(int(model.steps_done), step_fn)
        train_seconds = loop.elapsed
        head_report: dict[str, float] = {}
        if model.alphabet_head is not None:  # also after a ``seconds`` cap: evaluate needs a trained head
            if ckpt is not None:  # the paper's model is finished: keep it before the head trains
                self._save_training(ckpt, rng, train_seconds)
            head_report = self._fit_alphabet_head(data, n_train, codes, recorder)
        if ckpt is not None:
            self._save_training(ckpt, rng, train_seconds)
        model.eval()
        held = data.windows(k, slice(n_train, None))
        self.report = {
            "train_steps": float(step), "train_seconds": float(train_seconds),
            "fit_threads": float(torch.get_num_threads()), "transitions": float(data.transitions),
            "dropped_unstable_trajectories": float(data.dropped_unstable), "n_parameters": float(self.n_parameters),
            "final_loss": float(np.mean(self.loss_history[-20:])) if self.loss_history else float("nan"),
            "power": self.power(),
            **({"pca_variance_kept": float(self.encoder.variance_kept)} if hasattr(self.encoder, "variance_kept")
               else {}),
            **self.heldout_errors(held),
            **head_report,
        }
        try:
            img = self.prediction_figure(path=Path(context.work_dir) / FIGURE if context.work_dir else None)
            if img is not None:
                recorder.log_image("latent/predictions", img)
        except Exception as exc:  # a diagnostic must never sink a fit (e.g. no GL backend)
            self.report["figure_error"] = float("nan")
            context.extras.setdefault("latent_figure_error", repr(exc))

    def _code_steps(self, codes: np.ndarray, data: Dataset, n_train: int, rng: np.random.Generator) -> Any:
        """The step function of training on frozen codes: batches of code windows drawn from ``rng``, the
        Gram-smoothness term on the next codes of the batch's first ``gram_batch`` starts."""
        p, model, optimizer = self.preset, self._model(), self.optimizer
        assert optimizer is not None
        train = dataclasses.replace(data, states=codes, frames=None).windows(self.scene.horizon, slice(0, n_train))
        metric = model.iso_target() if self.trunk == "pca-init" else float(getattr(self.encoder, "metric", 1.0))
        batch = p.code_batch_size or p.batch_size

        def step(i: int) -> dict[str, torch.Tensor]:
            idx = rng.integers(0, len(train), size=batch)  # Windows.sample's draw
            b = train.gather(idx, device=self.device, pixels=False)
            nxt = None  # the Gram-smoothness term's codes, one control step after each window's start
            if p.gram_smooth_weight > 0:
                traj, when = train.index(idx[:p.gram_batch])  # None: the whole batch
                nxt = torch.from_numpy(np.ascontiguousarray(codes[traj, when + 1])).to(self.device)
            terms = model.losses_from_codes(b["states_t"], b["actions"], b["states_tk"], metric=metric,
                                            next_codes=nxt)
            return learned.finish_step(model, optimizer, terms, i, self.loss_history)

        return step

    @torch.no_grad()
    def data_codes(self, data: Dataset, *, latent: bool = False) -> np.ndarray:
        """(n, T+1, width) float32 codes of every collected observation: what the model trains on (a frozen
        encoder's codes; for the learned encoder's own model, warm-started, that model's), or with ``latent`` the
        model's z (what the alphabet head reads)."""
        obs = data.frames if self.observation == "pixels" else data.states
        assert obs is not None
        flat = obs.reshape(-1, *obs.shape[2:])
        m = self._model()

        def encode(x: np.ndarray) -> np.ndarray:
            if self.trunk in ("cnn", "pca-init"):
                return self._encode_frames(x)
            codes = self.encoder.encode(x)
            if self.trunk == "mlp" and latent:
                return m.encode(torch.from_numpy(codes).to(self.device)).cpu().numpy()
            return codes

        chunk = CODE_CHUNK if self.observation == "pixels" else len(flat)
        parts = [encode(flat[s:s + chunk]) for s in range(0, len(flat), chunk)]
        return np.concatenate(parts).reshape(*obs.shape[:2], -1)

    def _encode_frames(self, frames: np.ndarray) -> np.ndarray:
        m = self._model()
        return m.encode(m.prep(torch.from_numpy(np.ascontiguousarray(frames)).to(self.device))).cpu().numpy()

    def _fit_alphabet_head(self, data: Dataset, n_train: int, codes: np.ndarray | None,
                           recorder: Any) -> dict[str, float]:
        """Train the alphabet readout's head on the frozen codes of the first ``n_train`` trajectories (skipped when a
        resumed checkpoint holds a trained one); its own random stream, so the paper's training is the same as
        without it. Returns report figures (time, held-out relative error of the k-step change)."""
        import time

        p, model = self.preset, self._model()
        head = model.alphabet_head
        assert head is not None
        z = codes if codes is not None and self.trunk in ("none", "pca-init") else self.data_codes(data, latent=True)
        k = self.scene.horizon
        coded = dataclasses.replace(data, states=np.ascontiguousarray(z[..., :p.d_z]), frames=None)

        def tuples(part: Any) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
            b = part.gather(np.arange(len(part)), device=self.device, pixels=False)
            return b["states_t"].float(), model.scale_actions(b["actions"]), b["states_tk"].float()

        start = time.perf_counter()
        out: dict[str, float] = {"alphabet_sequences": float(len(self.alphabet)) if self.alphabet is not None else 0.0}
        if int(head.steps_done) < p.head_steps:
            rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(1)[0])

            def log(step: int, loss: float) -> None:
                if step % p.log_every == 0 or step == p.head_steps:
                    recorder.log_scalars(p.steps + step, {"latent/alphabet_head": loss}, prefix="train")

            with torch.enable_grad():
                losses = fit_head(head, *tuples(coded.windows(k, slice(0, n_train))), steps=p.head_steps,
                                  batch=p.head_batch, lr=p.head_lr, rng=rng, on_step=log)
            out["alphabet_head_final_loss"] = float(np.mean(losses[-20:]))
        out["alphabet_head_seconds"] = time.perf_counter() - start
        out["alphabet_head_heldout_rel_mse"] = head.relative_error(*tuples(coded.windows(k, slice(n_train, None))))
        return out

    # ------------------------------------------------------------------------------------- evaluation
    def inputs(self, obs: np.ndarray) -> torch.Tensor:
        """Observations -> the model's input: prepared frames for its own pixel encoder, else the encoder's codes."""
        m = self._model()
        if self.trunk in ("cnn", "pca-init"):
            return m.prep(torch.from_numpy(np.ascontiguousarray(obs)).to(self.device))
        return torch.from_numpy(self.encoder.encode(obs)).to(self.device)

    @torch.no_grad()
    def heldout_errors(self, held: Any, *, n_max: int = 2048) -> dict[str, float]:
        """Prediction errors on held-out windows: latent MSE (per component, and relative to the latent's variance)
        and, where the model or its encoder decodes frames, image MSE (per pixel, [0, 1] units) of the decoded
        prediction dec(A(z_t) b + c) against S_{t+k} and of the reconstruction."""
        m = self._model()
        m.eval()
        n = min(len(held), n_max)
        idx = np.linspace(0, len(held) - 1, n).astype(np.int64)
        decode = self._decoder()
        lat, img, rec, zs = [], [], [], []
        for chunk in np.array_split(idx, max(1, n // 512)):
            b = held.gather(chunk, device=self.device, pixels=self.observation == "pixels")
            o_t, o_tk = (b["frames_t"], b["frames_tk"]) if self.observation == "pixels" else (b["states_t"],
                                                                                              b["states_tk"])
            z_t, z_tk = (m.encode(self.inputs(o.cpu().numpy())) for o in (o_t, o_tk))
            A, c = m.transition(z_t)
            pred = m.predict(A, m.encode_actions(b["actions"]), c)
            lat.append((z_tk - pred).pow(2).mean(1))
            zs.append(z_tk)
            if decode is not None:
                target_t, target_tk = (self._target(o) for o in (o_t, o_tk))
                img.append((decode(pred) - target_tk).pow(2).flatten(1).mean(1))
                rec.append((decode(z_t) - target_t).pow(2).flatten(1).mean(1))
        z = torch.cat(zs)
        lat_mse = float(torch.cat(lat).mean())
        out = {"heldout_latent_mse": lat_mse,
               "heldout_latent_rel_mse": lat_mse / max(float(z.var(0).mean()), 1e-12)}
        if img:
            out.update(heldout_image_mse=float(torch.cat(img).mean()),
                       heldout_image_recon_mse=float(torch.cat(rec).mean()))
        return out

    def _decoder(self) -> Any:
        """What maps codes to (pooled, blurred) frames: the model's own decoder of frames, or the frozen encoder's
        ``decode``; None for a state estimator or an encoder without one."""
        m = self._model()
        if self.observation != "pixels":
            return None
        if m.decoder is not None and self.trunk in ("cnn", "pca-init"):
            return m.decode
        return getattr(self.encoder, "decode", None)

    def _target(self, frames: torch.Tensor) -> torch.Tensor:
        """Frames as the decoder's output sees them (pooled and blurred)."""
        if self.trunk in ("cnn", "pca-init"):
            return self._model().prep(frames)
        return self.encoder.prepare(frames)

    def evaluate(self, batch: StateBatch) -> np.ndarray:
        """(n,) empowerment in nats: water-filling on A(z(s)) with the preset's power and noise, or the alphabet
        readout's certified lower bound. Runs under ``torch.inference_mode`` in chunks of ``preset.eval_chunk``; a
        frozen encoder affine in pooled pixels (``pca``) goes through :class:`~empbench_latent.evaluation.FusedPCAMap`
        (the same z from one matrix product)."""
        model = self._model()
        model.eval()
        obs = batch.pixels if self.observation == "pixels" else batch.states
        if model.alphabet_head is not None:
            if self.preset.alphabet_value == "mc":
                return self.alphabet_information(obs)
            return self.alphabet_bounds(obs)[0]
        n = len(obs)
        out = np.empty(n)
        P, N = self.power(), self.preset.noise
        fused = self.fused_pca_map()
        step = self.preset.eval_chunk
        with torch.inference_mode():
            for s in range(0, n, step):
                chunk = np.ascontiguousarray(obs[s:s + step])
                A = model.transition(fused(chunk))[0] if fused is not None else model.channel(self.inputs(chunk))
                out[s:s + len(A)] = channel_capacity(A.cpu(), P, N)
        return np.maximum(np.nan_to_num(out, nan=0.0, posinf=0.0), 0.0)

    def alphabet_bounds(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """readout="alphabet": certified (lower, upper) capacity bounds (nats) of the head's predictions over the
        action alphabet, for observations (frames or raw states); ``evaluate`` returns the lower one (with
        ``alphabet_value="lower"``)."""
        lower, upper = np.empty(len(obs)), np.empty(len(obs))
        for sl, head, z, alphabet in self._alphabet_chunks(obs):
            lower[sl], upper[sl] = alphabet_capacity(head, z, alphabet, self.preset.noise, tol=self.preset.alphabet_tol)
        return lower, upper

    def alphabet_information(self, obs: np.ndarray) -> np.ndarray:
        """readout="alphabet": the head's channel information I(q) (nats) at the Blahut-Arimoto input distribution,
        by Monte Carlo with the preset's ``alphabet_mc_samples`` (a fixed draw), inside the certified bracket; what
        ``evaluate`` returns with ``alphabet_value="mc"``."""
        out = np.empty(len(obs))
        for sl, head, z, alphabet in self._alphabet_chunks(obs):
            out[sl] = alphabet_information(head, z, alphabet, self.preset.noise, tol=self.preset.alphabet_tol,
                                           mc_samples=self.preset.alphabet_mc_samples)
        return out

    def _alphabet_chunks(self, obs: np.ndarray) -> Iterator[tuple[slice, Any, torch.Tensor, torch.Tensor]]:
        """(slice, head, codes, scaled alphabet) for each ``eval_chunk`` of observations, under inference mode."""
        model = self._model()
        head = model.alphabet_head
        if head is None or self.alphabet is None:
            raise ValueError(f"preset {self.preset.name!r} has readout={self.preset.readout!r}, not 'alphabet'")
        if int(head.steps_done) == 0:
            raise ValueError("the alphabet head is untrained: fit the estimator (or load its checkpoint) first")
        alphabet = model.scale_actions(torch.from_numpy(self.alphabet.astype(np.float32)).to(self.device))
        step = self.preset.eval_chunk
        with torch.inference_mode():
            for s in range(0, len(obs), step):
                z = model.encode(self.inputs(obs[s:s + step])).float()
                yield slice(s, s + len(z)), head, z, alphabet

    def fused_pca_map(self) -> FusedPCAMap | None:
        """The fused evaluation path of a frozen encoder affine in pooled pixels, on the CPU (None otherwise)."""
        if (self.trunk != "none" or self.observation != "pixels" or self.device.type != "cpu"
                or not hasattr(self.encoder, "affine_map")):
            return None
        if self._fused is None:
            self._fused = FusedPCAMap(*self.encoder.affine_map())
        return self._fused

    def evaluate_states(self, raw_states: np.ndarray) -> np.ndarray:
        """Convenience for development: render (if pixels) and evaluate raw states."""
        from empbench.sim.envs import evaluate_raw

        return evaluate_raw(self, raw_states)

    # -------------------------------------------------------------------------------------- diagnostics
    @torch.no_grad()
    def prediction_figure(self, start: np.ndarray | None = None, action_sequences: np.ndarray | None = None, *,
                          path: str | Path | None = None) -> np.ndarray | None:
        """Seed Fig. 3: from one start, three action sequences; decoded latent predictions beside the true frames
        at t+k. Returns an RGB uint8 image (and writes a PNG to ``path`` if given); None where nothing decodes the
        predictions to frames (a state estimator, or an encoder without ``decode``)."""
        m = self._model()
        decode = self._decoder()
        if decode is None:
            return None
        from empbench.sim.envs import PixelRenderer
        from empbench.viewing.figures import prediction_panels

        scene, k, nu = self.scene, self.scene.horizon, self.scene.nu
        spec = scene.spec
        start = np.array(spec.start if start is None else start, dtype=np.float64)
        if action_sequences is None:
            lo, hi = spec.action_low, spec.action_high
            action_sequences = np.stack([np.broadcast_to(v, (k, nu)) for v in (lo, (lo + hi) / 2, hi)])
        action_sequences = np.asarray(action_sequences, dtype=np.float64).reshape(-1, k, nu)
        count = len(action_sequences)
        finals = scene.rollout(np.repeat(start[None], count, 0), action_sequences)
        with PixelRenderer(scene) as r:
            px_start, px_true = r.render(start[None]), r.render(finals)
        m.eval()
        z0 = m.encode(self.inputs(px_start)).repeat(count, 1)
        A, c = m.transition(z0)
        acts = torch.from_numpy(action_sequences.reshape(count, -1).astype(np.float32)).to(self.device)
        pred = decode(m.predict(A, m.encode_actions(acts), c))
        true = self._target(torch.from_numpy(px_true).to(self.device))
        as_rgb = lambda x: x[:, -3:].permute(0, 2, 3, 1).cpu().numpy()  # noqa: E731
        labels = [np.array2string(a[:, 0] if nu == 1 else a[0], precision=1) for a in action_sequences]
        return prediction_panels(px_start[0, ..., -3:], as_rgb(true), as_rgb(pred), labels,
                                 title=f"latent predictions, {scene.name}, k={k}", path=path)

    # -------------------------------------------------------------------------------------- checkpoints
    def _optimizers(self) -> dict[str, Any]:
        return {"opt": self.optimizer}

    def _extra_tensors(self) -> dict[str, Any]:
        """The frozen encoder's own state, so that a checkpoint loads without the encoder cache."""
        if self.encoder is None or self.trunk == "pca-init":
            return {}
        arrays, _ = self.encoder.state()
        return {f"encoder/{k}": torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}

    def _save_training(self, path: Path, rng: np.random.Generator, seconds: float) -> None:
        meta = {"numpy_rng": json.dumps(rng.bit_generator.state), "train_seconds": repr(seconds),
                "loss_history": json.dumps(self.loss_history)}
        if self.encoder is not None and self.trunk != "pca-init":
            meta["encoder_meta"] = json.dumps(self.encoder.state()[1])
        self.save_checkpoint(path, extra=meta)

    def _prepare_load(self, tensors: dict[str, Any], meta: dict[str, str]) -> None:
        """An unfitted estimator gets its frozen encoder from the checkpoint, then its model."""
        if self.model is None:
            if self.preset.encoder is not None and self.trunk != "pca-init":
                self.encoder = self._encoder_from(self.preset.encoder, tensors, meta)
            self.build(getattr(self.encoder, "code_dim", None))

def _check(p: Preset, observation: str) -> None:
    """Refuse an inconsistent preset before anything is built, naming the field."""
    check_schedule(p.lr_schedule)
    if p.readout not in READOUTS:
        raise ValueError(f"readout must be one of {', '.join(map(repr, READOUTS))}; got {p.readout!r}")
    if p.head not in HEADS:
        raise ValueError(f"head must be one of {', '.join(map(repr, HEADS))}; got {p.head!r}")
    if p.alphabet_value not in VALUES:
        raise ValueError(f"alphabet_value must be one of {', '.join(map(repr, VALUES))}; got {p.alphabet_value!r}")
    if p.alphabet_value == "mc" and p.alphabet_mc_samples < 1:
        raise ValueError(f"alphabet_mc_samples must be >= 1; got {p.alphabet_mc_samples!r}")
    if p.readout_sequences is not None and p.readout_sequences < 2:
        raise ValueError(f"readout_sequences must be >= 2 (or None for the scene's alphabet); got "
                         f"{p.readout_sequences}")
    if p.trunk == "cnn" and (p.encoder is not None or observation != "pixels"):
        raise ValueError(f"preset {p.name!r}: the paper's CNN (trunk 'cnn') reads frames, not an encoder's codes; "
                         "pass trunk='none' or 'mlp' with an encoder")
    if p.trunk != "cnn" and p.encoder is None:
        raise ValueError(f"preset {p.name!r}: trunk {p.trunk!r} reads an encoder's codes; name one (encoder='pca')")
    if p.warm_start and p.encoder != "learned":
        raise ValueError(f"preset {p.name!r}: warm_start continues the 'learned' encoder's training; its encoder is "
                         f"{p.encoder!r}")
    if p.warm_start and not (p.joint_steps is not None and 0 <= p.joint_steps <= p.steps):
        raise ValueError(f"joint_steps must be in [0, steps = {p.steps}]; got {p.joint_steps}")
    code_batch = p.code_batch_size or p.batch_size
    if p.gram_batch is not None and not 1 <= p.gram_batch <= code_batch:
        raise ValueError(f"gram_batch must be in [1, {code_batch}] (the code batch size), or None for the whole "
                         f"batch; got {p.gram_batch}")
