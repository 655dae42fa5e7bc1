"""The variational estimator (Mohamed & Rezende 2015): fit, evaluate, checkpoints.

Training maximises, over the source omega and the planning distribution q, the Barber-Agakov lower bound

    I(u; s' | s) >= B(s) = H(omega(.|s)) + E_{u ~ omega(.|s), s' ~ p(.|s, u)} [log q(u | s, s')]

with every u drawn from omega and executed in the env (:class:`~empbench_variational.sampler.ChannelSampler`).
Gradients: q (and the encoders) by maximum likelihood of the sampled u; the entropy term of omega
analytically; the E log q term of omega by the score function E[(log q - c(s)) grad log omega(u|s)] with the
critic c(s) as baseline, because s' depends on u only through the simulator, whose derivatives are not read.
There is no beta and no annealing: every logged value of B is the bound itself (project guide, section 2).

Evaluation (a choice, recorded here and in docs/variational.md): the estimate at a grid state is
H(omega(.|s)) + c(s), where c(s) is a critic network regressed during training onto the sampled log q(u|s,s')
values, i.e. an amortised estimate of E[log q] at s. It needs only the observation of s (rendered frames for the
pixel estimator), so evaluation runs no rollouts, never writes a grid state into the simulator, costs no env
transitions, and both estimators register ``needs_simulator=False``. The price: c(s) is a regression, not a Monte
Carlo average, so at a given state it can miss the bound in either direction. :attr:`VariationalEstimator.report`
therefore holds, on fresh tuples from reset states drawn after training, the Monte Carlo bound
(mean of log q - log omega) next to the amortised estimate at the same starts (``heldout_bound_mc`` vs
``heldout_bound_amortised``); those rollouts are counted as fit transitions. Values are clipped at 0 (I >= 0, so
max(B, 0) is still a lower bound), in nats.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from empbench.contract.estimator import FitContext, NullRecorder, StateBatch
from empbench.contract.registry import with_encoder
from empbench.contract.scene import Scene
from empbench.learning.checkpoints import CheckpointMixin
from empbench.learning.training import StepLoop, device_for, seeded_build, use_threads
from empbench.sim.envs import evaluate_raw
from empbench_variational.model import VariationalModel
from empbench_variational.presets import Preset, get_preset
from empbench_variational.sampler import ChannelSampler

CHECKPOINT = "variational_checkpoint.safetensors"
FORMAT_VERSION = "2"
ARCH_FIELDS = ("pool", "conv", "d_z", "state_hidden", "hidden", "encoder", "blur")

torch.set_flush_denormal(True)  # denormals slow CPU training (project guide, section 4)


class VariationalEstimator(CheckpointMixin):
    """Variational empowerment: E(s) = max(0, H(omega(.|s)) + c(s)) in nats (see module docstring).

    ``observation`` "pixels" (default) or "state"; ``encoder`` (pixels) replaces the preset's with its default
    settings. After :meth:`fit`, :attr:`report` holds the held-out bound and training statistics (for metrics.json),
    :attr:`loss_history` the negative bound per step and :attr:`term_history` the (entropy, E log q) pair per step.
    """

    checkpoint_name, checkpoint_format, arch_fields = "variational", FORMAT_VERSION, ARCH_FIELDS

    def __init__(self, scene: Scene, *, preset: str | Preset = "cpu", seed: int = 0, device: str = "cpu",
                 observation: str = "pixels", encoder: str | None = None,
                 encoder_settings: dict[str, Any] | None = None, **overrides: Any) -> None:
        if observation not in ("pixels", "state"):
            raise ValueError(f"observation must be 'pixels' or 'state', got {observation!r}")
        self.scene = scene
        p = get_preset(preset, **overrides) if isinstance(preset, str) else preset
        self.preset = p = with_encoder(p, "encoder", encoder, encoder_settings)
        self.seed = int(seed)
        self.device = device_for(device)
        self.observation = observation
        self.report: dict[str, float] = {}
        self.loss_history: list[float] = []
        self.term_history: list[tuple[float, float]] = []
        self.encoder: Any = None  # a frozen encoder's codes (None: the model's own CNN of the frames)
        self.model: VariationalModel | None = None
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(self.seed)

    @property
    def representation(self) -> str:
        if self.observation == "state":
            return "state"
        return "cnn" if self.preset.encoder == "cnn" else "codes"

    def encoder_settings(self) -> dict[str, Any]:
        """What the preset asks its encoder for: the ``pca`` encoder on reset-state frames from the preset's fields,
        or a plugin encoder's listed settings."""
        p = self.preset
        if p.encoder == "pca" and p.encoder_settings is None:
            return {"d_z": p.d_z, "pool": p.pool, "blur": p.blur, "frames": p.pca_frames, "source": "resets"}
        return dict(p.encoder_settings or {})

    def build(self) -> VariationalModel:
        """The networks and their optimizers from the seed (after the encoder, whose codes they read)."""
        from empbench.sim.envs import IMAGE_SIZE

        spec, scene, p = self.scene.spec, self.scene, self.preset
        self.model = seeded_build(self.seed, lambda: VariationalModel(
            p, representation=self.representation, action_dim=scene.action_dim, action_low=spec.action_low,
            action_high=spec.action_high, obs_shape=(IMAGE_SIZE, IMAGE_SIZE, 3 * spec.frames),
            code_dim=getattr(self.encoder, "code_dim", None), state_dim=scene.state_dim).to(self.device))
        m = self.model
        main = [q for name, q in m.named_parameters() if not name.startswith("omega_head.")]
        self.optimizer = torch.optim.Adam(main, lr=p.lr)
        self.omega_optimizer = torch.optim.Adam(m.omega_head.parameters(), lr=p.lr_omega)
        return m

    def _model(self) -> VariationalModel:
        if self.model is None:
            raise ValueError("the estimator is not fitted: call fit (or load_checkpoint) first")
        return self.model

    # -------------------------------------------------------------------------------------------- info
    @property
    def n_parameters(self) -> int:
        return sum(p.numel() for p in self._model().parameters())

    @property
    def n_envs(self) -> int:
        return self.preset.envs if self.observation == "pixels" else self.preset.envs_state

    @property
    def n_steps(self) -> int:
        return self.preset.steps if self.observation == "pixels" else self.preset.steps_state

    def _tensor(self, obs: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(np.ascontiguousarray(obs))
        if t.dtype == torch.float64:
            t = t.float()
        return t.to(self.device)

    def _inputs(self, obs: np.ndarray) -> torch.Tensor:
        """Start observations -> the model's prepared input: pooled frames for its CNN, else the encoder's codes."""
        if self.encoder is None:
            return self._model().prep(self._tensor(obs))
        return torch.from_numpy(self.encoder.encode(np.asarray(obs))).to(self.device)

    def _end(self, end: np.ndarray) -> torch.Tensor:
        """What q is given of the end point: frames for the CNN, a frozen pixel encoder's codes, or the scaled
        displacement of the state."""
        if self.representation == "codes":
            return torch.from_numpy(self.encoder.encode(end)).to(self.device)
        return self._tensor(end)

    # --------------------------------------------------------------------------------------- one step
    def _terms(self, sampler: ChannelSampler, *, train: bool) -> dict[str, torch.Tensor]:
        """Draw u ~ omega at the sampler's current starts, execute, and compute the bound's terms and losses."""
        m, scene = self._model(), self.scene
        x = self._inputs(sampler.start_observation())
        z = m.encoder(x)
        omega = m.omega(z)
        with torch.no_grad():
            u = omega.sample(self.generator)
        actions = m.squash(u).double().cpu().numpy().reshape(len(u), scene.horizon, scene.nu)
        out = sampler.step(actions)
        end = self._end(out["end"])
        if train and m.has_end_scale and int(m.steps_done) == 0:
            # data-dependent input scale of the end point, from the first batch only (state: at least the noise)
            m.set_end_scale(x, end, float(scene.spec.noise_std) if self.observation == "state" else 1e-3)
        log_q = m.q(z, m.encode_end(x, end)).log_prob(u)
        entropy = omega.entropy()
        log_omega = omega.log_prob(u)
        value = m.value(z, omega)
        adv = (log_q - value).detach()
        return {
            "entropy": entropy.mean(),
            "e_log_q": log_q.mean(),
            "bound": (entropy + log_q).mean().detach(),
            "bound_mc": (log_q - log_omega).detach(),  # per-sample, unbiased for B(s) at each start
            "amortised": (entropy + value).detach(),
            "loss_q": -log_q.mean(),
            "loss_critic": (value - log_q.detach()).pow(2).mean(),
            "loss_omega": -(entropy.mean() + (adv * log_omega).mean()),
            "omega_log_std": omega.log_diag().mean().detach(),
        }

    # --------------------------------------------------------------------------------------- training
    def fit(self, context: FitContext) -> None:
        """The encoder (a frozen one's codes, where the preset names one), then omega, q and the critic for the
        preset's fixed number of steps, sampling in the env."""
        from empbench.running.encoders import EncoderService

        p = self.preset
        use_threads(p.threads if context.threads is None else context.threads)
        name = "identity" if self.observation == "state" else (None if p.encoder == "cnn" else p.encoder)
        if name is not None:
            self.encoder = (context.encoders or EncoderService()).get(
                name, context, settings=self.encoder_settings() if self.observation == "pixels" else {},
                observation=self.observation, seed=self.seed)
        m = self.build()
        sampler = ChannelSampler(self.scene, self.n_envs, windows_per_reset=p.windows_per_reset,
                                 pixels=self.observation == "pixels", seed=self.seed)
        ckpt = Path(context.work_dir) / CHECKPOINT if context.work_dir is not None else None
        train_seconds = 0.0
        if ckpt is not None and ckpt.is_file():
            meta = self.load_checkpoint(ckpt, optimizer=True, sampler=sampler)
            train_seconds = float(meta.get("train_seconds", 0.0))
        omega_params = list(m.omega_head.parameters())
        main_params = [q for g in self.optimizer.param_groups for q in g["params"]]

        def step(i: int) -> dict[str, float]:
            t = self._terms(sampler, train=True)
            update_omega = i >= p.omega_warmup
            loss = t["loss_q"] + t["loss_critic"] + (t["loss_omega"] if update_omega else 0.0)
            self.optimizer.zero_grad(set_to_none=True)
            self.omega_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(main_params, p.grad_clip)
            self.optimizer.step()
            if update_omega:
                torch.nn.utils.clip_grad_norm_(omega_params, p.grad_clip)
                self.omega_optimizer.step()
            m.steps_done.fill_(i + 1)
            h, lq = float(t["entropy"].detach()), float(t["e_log_q"].detach())
            if not (math.isfinite(h) and math.isfinite(lq)):
                raise FloatingPointError(f"variational[{p.name}]: the bound became non-finite at step {i + 1} "
                                         f"(entropy {h}, E log q {lq})")
            self.loss_history.append(-(h + lq))
            self.term_history.append((h, lq))
            return {"entropy": h, "e_log_q": lq, "bound": h + lq, "loss_critic": float(t["loss_critic"].detach()),
                    "omega_log_std": float(t["omega_log_std"])}

        loop = StepLoop(name=f"variational[{p.name}] {self.scene.name}", steps=self.n_steps, prefix="variational",
                        log_every=p.log_every, checkpoint_every=p.checkpoint_every, loss_key="bound",
                        save=None if ckpt is None else lambda s: self._save_training(ckpt, sampler, loop.elapsed),
                        recorder=context.recorder or NullRecorder(), progress=context.progress,
                        elapsed=train_seconds, shown=("entropy", "e_log_q", "bound"))
        try:
            m.train()
            step_count = loop.run(int(m.steps_done), step)
            train_seconds = loop.elapsed
            if ckpt is not None:
                self._save_training(ckpt, sampler, train_seconds)
            m.eval()
            held = self.heldout_bound(p.heldout)
        finally:
            sampler.close()
        context.count_transitions(sampler.transitions + int(held.pop("transitions")))
        last = self.term_history[-50:]
        self.report = {
            "train_steps": float(step_count),
            "train_seconds": float(train_seconds),
            "train_transitions": float(sampler.transitions),
            "n_parameters": float(self.n_parameters),
            "final_entropy": float(np.mean([a for a, _ in last])) if last else float("nan"),
            "final_e_log_q": float(np.mean([b for _, b in last])) if last else float("nan"),
            "final_bound": float(-np.mean(self.loss_history[-50:])) if self.loss_history else float("nan"),
            **held,
        }
        if hasattr(self.encoder, "variance_kept"):
            self.report["pca_variance_kept"] = float(self.encoder.variance_kept)

    @torch.no_grad()
    def heldout_bound(self, n: int) -> dict[str, float]:
        """The Monte Carlo bound on ``n`` fresh tuples, each from a new reset-distribution start (one window per
        reset), next to the amortised estimate H + c at the same starts. Seeded apart from training."""
        self._model().eval()
        sampler = ChannelSampler(self.scene, min(n, self.preset.eval_chunk), windows_per_reset=1,
                                 pixels=self.observation == "pixels", seed=self.seed + 7919)
        mc: list[np.ndarray] = []
        am: list[np.ndarray] = []
        try:
            while sum(len(x) for x in mc) < n:
                t = self._terms(sampler, train=False)
                mc.append(t["bound_mc"].cpu().numpy())
                am.append(t["amortised"].cpu().numpy())
        finally:
            sampler.close()
        bmc, bam = np.concatenate(mc)[:n], np.concatenate(am)[:n]
        return {"heldout_bound_mc": float(bmc.mean()),
                "heldout_bound_mc_sem": float(bmc.std(ddof=1) / math.sqrt(len(bmc))) if len(bmc) > 1 else 0.0,
                "heldout_bound_amortised": float(bam.mean()),
                "heldout_tuples": float(len(bmc)), "transitions": float(sampler.transitions)}

    # ------------------------------------------------------------------------------------- evaluation
    @torch.no_grad()
    def terms(self, batch: StateBatch) -> tuple[np.ndarray, np.ndarray]:
        """(entropy H(omega(.|s)), critic c(s)) per state of the batch, nats (no clipping)."""
        model = self._model()
        model.eval()
        obs = batch.pixels if self.observation == "pixels" else batch.states
        hs, cs = np.empty(len(obs)), np.empty(len(obs))
        with torch.inference_mode():  # no autograd bookkeeping at all (no_grad still tracks versions)
            for s in range(0, len(obs), self.preset.eval_chunk):
                h, c = model.bound_at(self._inputs(obs[s:s + self.preset.eval_chunk]))
                hs[s:s + len(h)] = h.double().cpu().numpy()
                cs[s:s + len(c)] = c.double().cpu().numpy()
        return hs, cs

    def evaluate(self, batch: StateBatch) -> np.ndarray:
        """(n,) empowerment in nats: max(0, H(omega(.|s)) + c(s)); no rollouts, no retraining."""
        h, c = self.terms(batch)
        return np.maximum(np.nan_to_num(h + c, nan=0.0, posinf=0.0, neginf=0.0), 0.0)

    def evaluate_states(self, raw_states: np.ndarray) -> np.ndarray:
        """Convenience for development: render (if pixels) and evaluate raw states."""
        return evaluate_raw(self, raw_states)

    # -------------------------------------------------------------------------------------- checkpoints
    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"opt": self.optimizer, "opt_omega": self.omega_optimizer}

    def _extra_tensors(self) -> dict[str, torch.Tensor]:
        """The generator, and a frozen encoder's own state so that a checkpoint loads without the encoder cache."""
        arrays = self.encoder.state()[0] if self.encoder is not None else {}
        return {"generator": self.generator.get_state(),
                **{f"encoder/{k}": torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}}

    @property
    def encoder_name(self) -> str | None:
        if self.observation == "state":
            return "identity"
        return None if self.preset.encoder == "cnn" else self.preset.encoder

    def _prepare_load(self, tensors: dict[str, Any], meta: dict[str, str]) -> None:
        """An unfitted estimator gets a frozen encoder from the checkpoint, then its networks."""
        if self.model is None:
            if self.encoder_name is not None:
                self.encoder = self._encoder_from(self.encoder_name, tensors, meta)
            self.build()

    def _save_training(self, path: Path, sampler: ChannelSampler, seconds: float) -> None:
        arrays, smeta = sampler.state_dict()
        extra = {f"sampler_{k}": v for k, v in smeta.items()}
        extra.update(train_seconds=repr(seconds), loss_history=json.dumps(self.loss_history),
                     term_history=json.dumps(self.term_history))
        if self.encoder is not None:
            extra["encoder_meta"] = json.dumps(self.encoder.state()[1])
        self.save_checkpoint(path, extra=extra, tensors={f"sampler/{k}": torch.from_numpy(np.ascontiguousarray(v))
                                                         for k, v in arrays.items()})

    def _load_extra(self, tensors: dict[str, Any], meta: dict[str, str], **options: Any) -> None:
        """The generator; with ``sampler`` (and a training checkpoint) also the envs' states and random stream, so
        training resumes exactly."""
        if "generator" in tensors:
            self.generator.set_state(tensors["generator"])
        sampler: ChannelSampler | None = options.get("sampler")
        if sampler is not None and "sampler_rng" in meta:
            arrays = {k.removeprefix("sampler/"): v.numpy() for k, v in tensors.items() if k.startswith("sampler/")}
            sampler.load_state_dict(arrays, {k.removeprefix("sampler_"): v for k, v in meta.items()
                                             if k.startswith("sampler_")})
            self.loss_history = json.loads(meta.get("loss_history", "[]"))
            self.term_history = [tuple(x) for x in json.loads(meta.get("term_history", "[]"))]
