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

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from empbench.contract.estimator import FitContext, NullRecorder, StateBatch
from empbench.contract.scene import Scene
from empbench.learning.checkpoints import CheckpointMixin
from empbench.learning.nn import PCAEncoder, StateFeatures
from empbench.sim.collect import start_sets
from empbench.sim.envs import evaluate_raw
from empbench_contrastive.model import ContrastiveModel, SetTensors, set_bounds, train
from empbench_contrastive.presets import Preset, get_preset

CHECKPOINT = "contrastive_checkpoint.safetensors"
FORMAT_VERSION = "1"
ARCH_FIELDS = ("hidden", "d_critic", "critic", "critic_pixels", "pool", "blur", "d_z")
DATA_SEED, HELDOUT_SEED, PCA_SEED = 1_000_003, 7_919, 104_729  # offsets: each random stream its own

torch.set_flush_denormal(True)  # denormals slow CPU training (GUIDE section 4)


class ContrastiveEstimator(CheckpointMixin):
    """Contrastive empowerment: E(s) = clip(c(s), 0, log K) in nats, c regressed on the InfoNCE bound.

    ``observation`` "pixels" (default) or "state". After :meth:`fit`, :attr:`report` holds the held-out bound and
    training statistics (for metrics.json), :attr:`bound_history` the mean training bound per step.
    """

    checkpoint_name, checkpoint_format, arch_fields = "contrastive", FORMAT_VERSION, ARCH_FIELDS

    def __init__(self, scene: Scene, *, preset: str | Preset = "cpu", seed: int = 0, device: str = "cpu",
                 observation: str = "pixels", **overrides: Any) -> None:
        if observation not in ("pixels", "state"):
            raise ValueError(f"observation must be 'pixels' or 'state', got {observation!r}")
        self.scene = scene
        self.preset = get_preset(preset, **overrides) if isinstance(preset, str) else preset
        self.seed = int(seed)
        self.device = torch.device(device)
        self.observation = observation
        self.report: dict[str, float] = {}
        self.bound_history: list[float] = []
        torch.manual_seed(self.seed)
        spec, p = scene.spec, self.preset
        encoder = None
        if observation == "pixels":
            from empbench.sim.envs import IMAGE_SIZE

            self.frame_shape: tuple[int, ...] = (IMAGE_SIZE, IMAGE_SIZE, 3 * spec.frames)
            encoder = PCAEncoder(p, 3 * spec.frames, IMAGE_SIZE)
            start_dim = end_dim = p.d_z
        else:
            self.features = StateFeatures(spec.state_scale, spec.state_wrap)
            start_dim, end_dim = self.features.dim, scene.state_dim
        self.model = ContrastiveModel(start_dim=start_dim, action_dim=scene.action_dim, end_dim=end_dim,
                                      hidden=p.hidden, d_critic=p.d_critic, action_low=spec.action_low,
                                      action_high=spec.action_high, encoder=encoder,
                                      critic=p.critic_pixels if observation == "pixels" else p.critic
                                      ).to(self.device)
        self.optimizer = torch.optim.Adam([q for n, q in self.model.named_parameters()
                                           if not n.startswith("encoder.")], lr=p.lr)
        self.generator = torch.Generator(device="cpu")
        self.generator.manual_seed(self.seed)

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
        return sum(q.numel() for n, q in self.model.named_parameters() if not n.startswith("encoder."))

    # ------------------------------------------------------------------------------------ embeddings
    def _check_obs(self, obs: np.ndarray) -> None:
        want = self.frame_shape if self.observation == "pixels" else (self.scene.state_dim,)
        if obs.ndim != 1 + len(want) or tuple(obs.shape[1:]) != tuple(want):
            kind = "frames" if self.observation == "pixels" else "raw states"
            raise ValueError(f"contrastive[{self.observation}]: expected {kind} of shape (n, "
                             f"{', '.join(map(str, want))}), got {tuple(obs.shape)}")

    @torch.no_grad()
    def start_features(self, obs: np.ndarray) -> torch.Tensor:
        """Start observations (raw states (n, d), or uint8 frames (n, H, W, C)) -> features (n, d_s) float32."""
        self._check_obs(obs)
        t = torch.from_numpy(np.ascontiguousarray(obs)).to(self.device)
        if self.observation == "pixels":
            enc = self.model.encoder
            return enc(enc.prep(t))
        f = self.features(t.cpu()).float()
        return f.to(self.device)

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

    def _fit_pca(self) -> float | None:
        """Fit the fixed embedding (pixels) to ``pca_frames`` reset-state frames, once (a resumed model carries
        it). Returns the variance fraction kept."""
        enc = getattr(self.model, "encoder", None)
        if enc is None or bool(enc.fitted):
            return None
        from empbench.sim.envs import PixelRenderer

        rng = np.random.default_rng(self.seed + PCA_SEED)
        states = self.scene.sample_reset(rng, self.preset.pca_frames)
        with PixelRenderer(self.scene) as renderer:
            x = enc.prep(torch.from_numpy(renderer.render(states)).to(self.device))
        return enc.fit(x)

    # --------------------------------------------------------------------------------------- training
    def fit(self, context: FitContext) -> None:
        """Collect the start sets, then train the critic and the head for the preset's fixed number of steps."""
        from tqdm.auto import tqdm

        p = self.preset
        if p.threads is not None:
            torch.set_num_threads(int(p.threads))
        torch.manual_seed(self.seed)
        ckpt = Path(context.work_dir) / CHECKPOINT if context.work_dir is not None else None
        train_seconds = 0.0
        if ckpt is not None and ckpt.is_file():
            meta = self.load_checkpoint(ckpt, optimizer=True)
            train_seconds = float(meta.get("train_seconds", 0.0))
            self.bound_history = [float(v) for v in meta.get("bound_history", "").split(",") if v]
        t0 = time.perf_counter()
        pca_kept = self._fit_pca()
        data, transitions, dropped = self._sets(self.n_starts, self.seed + DATA_SEED)
        if int(self.model.steps_done) == 0:
            self.model.set_end_scale(data.y, float(self.scene.spec.noise_std) if self.observation == "state"
                                     else 1e-3)
        collect_seconds = time.perf_counter() - t0
        recorder = context.recorder or NullRecorder()
        bar = tqdm(total=p.steps, initial=int(self.model.steps_done), disable=not context.progress, leave=False,
                   desc=f"contrastive[{p.name}] {self.scene.name}", unit="step")
        start = time.perf_counter() - train_seconds

        def on_step(step: int, bound: float, head_loss: float) -> None:
            self.bound_history.append(bound)
            bar.update(1)
            if step % p.log_every == 0 or step == p.steps:
                recorder.log_scalars(step, {"contrastive/bound": bound, "contrastive/head_loss": head_loss,
                                            "contrastive/log_k": self.log_k}, prefix="train")
                bar.set_postfix({"B": f"{bound:.3g}", "logK": f"{self.log_k:.3g}"})
            if ckpt is not None and step % p.checkpoint_every == 0 and step < p.steps:
                self._save_training(ckpt, time.perf_counter() - start)

        with bar:
            train(self.model, self.optimizer, data, steps=p.steps, batch_starts=p.batch_starts,
                  generator=self.generator, grad_clip=p.grad_clip, on_step=on_step)
        train_seconds = time.perf_counter() - start
        if ckpt is not None:
            self._save_training(ckpt, train_seconds)
        train_bound, _ = set_bounds(self.model, data)
        del data
        held, held_transitions, held_dropped = self._sets(p.heldout, self.seed + HELDOUT_SEED)
        bmc, bam = set_bounds(self.model, held)
        context.count_transitions(transitions + held_transitions)
        last = self.bound_history[-50:]
        self.report = {
            "log_k": self.log_k,
            "per_start": float(self.per_start),
            "train_starts": float(self.n_starts),
            "train_steps": float(int(self.model.steps_done)),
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
        if pca_kept is not None:
            self.report["pca_variance_kept"] = pca_kept

    # ------------------------------------------------------------------------------------- evaluation
    @torch.no_grad()
    def amortised(self, batch: StateBatch) -> np.ndarray:
        """c(s) per state of the batch, nats, unclipped."""
        self.model.eval()
        obs = batch.pixels if self.observation == "pixels" else batch.states
        self._check_obs(np.asarray(obs))
        out = np.empty(len(obs))
        with torch.inference_mode():
            for s in range(0, len(obs), self.preset.eval_chunk):
                c = self.model.value(self.start_features(obs[s:s + self.preset.eval_chunk]))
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
        return {"generator": self.generator.get_state()}

    def _save_training(self, path: Path, seconds: float) -> None:
        self.save_checkpoint(path, extra={"train_seconds": repr(seconds),
                                          "bound_history": ",".join(repr(b) for b in self.bound_history)})

    def _load_extra(self, tensors: dict[str, Any], meta: dict[str, str], **options: Any) -> None:
        if "generator" in tensors:
            self.generator.set_state(tensors["generator"])
