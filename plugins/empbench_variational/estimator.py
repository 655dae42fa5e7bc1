"""The variational estimator (Mohamed & Rezende 2015): fit, evaluate, checkpoints.

Training maximises, over the source omega and the planning distribution q, the Barber-Agakov lower bound

    I(u; s' | s) >= B(s) = H(omega(.|s)) + E_{u ~ omega(.|s), s' ~ p(.|s, u)} [log q(u | s, s')]

with every u drawn from omega and executed in the env (:class:`~empbench_variational.sampler.ChannelSampler`).
Gradients: q (and the encoders) by maximum likelihood of the sampled u; the entropy term of omega
analytically; the E log q term of omega by the score function E[(log q - c(s)) grad log omega(u|s)] with the
critic c(s) as baseline, because s' depends on u only through the simulator, whose derivatives are not read.
There is no beta and no annealing: every logged value of B is the bound itself (GUIDE section 2).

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
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from empbench.contract.estimator import FitContext, NullRecorder, StateBatch
from empbench.contract.scene import Scene
from empbench.learning.checkpoints import CheckpointMixin
from empbench.learning.nn import StateFeatures
from empbench.sim.envs import evaluate_raw
from empbench_variational.model import VariationalModel
from empbench_variational.presets import Preset, get_preset
from empbench_variational.sampler import ChannelSampler

CHECKPOINT = "variational_checkpoint.safetensors"
FORMAT_VERSION = "1"
ARCH_FIELDS = ("pool", "conv", "d_z", "state_hidden", "hidden", "encoder", "blur")

torch.set_flush_denormal(True)  # denormals slow CPU training (GUIDE section 4)


class VariationalEstimator(CheckpointMixin):
    """Variational empowerment: E(s) = max(0, H(omega(.|s)) + c(s)) in nats (see module docstring).

    ``observation`` "pixels" (default) or "state". After :meth:`fit`, :attr:`report` holds the held-out bound
    and training statistics (for metrics.json), :attr:`loss_history` the negative bound per step and
    :attr:`term_history` the (entropy, E log q) pair per step.
    """

    checkpoint_name, checkpoint_format, arch_fields = "variational", FORMAT_VERSION, ARCH_FIELDS

    def __init__(self, scene: Scene, *, preset: str | Preset = "cpu", seed: int = 0, device: str = "cpu",
                 observation: str = "pixels", **overrides: Any) -> None:
        self.scene = scene
        self.preset = get_preset(preset, **overrides) if isinstance(preset, str) else preset
        self.seed = int(seed)
        self.device = torch.device(device)
        self.observation = observation
        self.report: dict[str, float] = {}
        self.loss_history: list[float] = []
        self.term_history: list[tuple[float, float]] = []
        torch.manual_seed(self.seed)
        spec = scene.spec
        obs_shape = None
        if observation == "pixels":
            from empbench.sim.envs import IMAGE_SIZE

            obs_shape = (IMAGE_SIZE, IMAGE_SIZE, 3 * spec.frames)
        self.model = VariationalModel(self.preset, observation=observation, action_dim=scene.action_dim,
                                      action_low=spec.action_low, action_high=spec.action_high,
                                      obs_shape=obs_shape, state_dim=scene.state_dim,
                                      state_features=StateFeatures(spec.state_scale, spec.state_wrap)
                                      ).to(self.device)
        if observation == "state":
            self.model.features.scale = self.model.features.scale.to(self.device)
            self.model.features.wrap = self.model.features.wrap.to(self.device)
        m = self.model
        main = [p for name, p in m.named_parameters() if not name.startswith("omega_head.")]
        self.optimizer = torch.optim.Adam(main, lr=self.preset.lr)
        self.omega_optimizer = torch.optim.Adam(m.omega_head.parameters(), lr=self.preset.lr_omega)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(self.seed)

    # -------------------------------------------------------------------------------------------- info
    @property
    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.model.parameters())

    @property
    def n_envs(self) -> int:
        return self.preset.envs if self.observation == "pixels" else self.preset.envs_state

    @property
    def n_steps(self) -> int:
        return self.preset.steps if self.observation == "pixels" else self.preset.steps_state

    def _tensor(self, obs: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(np.ascontiguousarray(obs))
        if t.dtype == torch.float64 and self.observation == "state":
            t = t.float()
        return t.to(self.device)

    # --------------------------------------------------------------------------------------- one step
    def _terms(self, sampler: ChannelSampler, *, train: bool) -> dict[str, torch.Tensor]:
        """Draw u ~ omega at the sampler's current starts, execute, and compute the bound's terms and losses."""
        m, scene = self.model, self.scene
        x = m.prep(self._tensor(sampler.start_observation()))
        z = m.encoder(x)
        omega = m.omega(z)
        with torch.no_grad():
            u = omega.sample(self.generator)
        actions = m.squash(u).double().cpu().numpy().reshape(len(u), scene.horizon, scene.nu)
        out = sampler.step(actions)
        end = self._tensor(out["end"])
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
        """Train omega, q and the critic for the preset's fixed number of steps, sampling in the env."""
        from tqdm.auto import tqdm

        p = self.preset
        if p.threads is not None:
            torch.set_num_threads(int(p.threads))
        torch.manual_seed(self.seed)
        sampler = ChannelSampler(self.scene, self.n_envs, windows_per_reset=p.windows_per_reset,
                                 pixels=self.observation == "pixels", seed=self.seed)
        ckpt = Path(context.work_dir) / CHECKPOINT if context.work_dir is not None else None
        train_seconds = 0.0
        if ckpt is not None and ckpt.is_file():
            meta = self.load_checkpoint(ckpt, optimizer=True, sampler=sampler)
            train_seconds = float(meta.get("train_seconds", 0.0))
        pca_kept = self._fit_pca()
        step = int(self.model.steps_done)
        recorder = context.recorder or NullRecorder()
        omega_params = list(self.model.omega_head.parameters())
        main_params = [q for g in self.optimizer.param_groups for q in g["params"]]
        self.model.train()
        start = time.perf_counter() - train_seconds
        bar = tqdm(total=self.n_steps, initial=step, desc=f"variational[{p.name}] {self.scene.name}", unit="step",
                   disable=not context.progress, leave=False)
        last_ckpt = step
        try:
            with bar:
                while step < self.n_steps:
                    t = self._terms(sampler, train=True)
                    update_omega = step >= p.omega_warmup
                    loss = t["loss_q"] + t["loss_critic"] + (t["loss_omega"] if update_omega else 0.0)
                    self.optimizer.zero_grad(set_to_none=True)
                    self.omega_optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(main_params, p.grad_clip)
                    self.optimizer.step()
                    if update_omega:
                        torch.nn.utils.clip_grad_norm_(omega_params, p.grad_clip)
                        self.omega_optimizer.step()
                    step += 1
                    self.model.steps_done.fill_(step)
                    h, lq = float(t["entropy"].detach()), float(t["e_log_q"].detach())
                    if not (math.isfinite(h) and math.isfinite(lq)):
                        raise FloatingPointError(f"variational[{p.name}]: the bound became non-finite at step "
                                                 f"{step} (entropy {h}, E log q {lq})")
                    self.loss_history.append(-(h + lq))
                    self.term_history.append((h, lq))
                    bar.update(1)
                    if step % p.log_every == 0 or step == self.n_steps:
                        vals = {"entropy": h, "e_log_q": lq, "bound": h + lq,
                                "loss_critic": float(t["loss_critic"].detach()),
                                "omega_log_std": float(t["omega_log_std"])}
                        recorder.log_scalars(step, {f"variational/{n}": v for n, v in vals.items()}, prefix="train")
                        bar.set_postfix({"H": f"{h:.3g}", "Elogq": f"{lq:.3g}", "B": f"{h + lq:.3g}"})
                    if ckpt is not None and step - last_ckpt >= p.checkpoint_every:
                        self._save_training(ckpt, sampler, time.perf_counter() - start)
                        last_ckpt = step
            train_seconds = time.perf_counter() - start
            if ckpt is not None:
                self._save_training(ckpt, sampler, train_seconds)
            self.model.eval()
            held = self.heldout_bound(p.heldout)
        finally:
            sampler.close()
        context.count_transitions(sampler.transitions + int(held.pop("transitions")))
        last = self.term_history[-50:]
        self.report = {
            "train_steps": float(step),
            "train_seconds": float(train_seconds),
            "train_transitions": float(sampler.transitions),
            "n_parameters": float(self.n_parameters),
            "final_entropy": float(np.mean([a for a, _ in last])) if last else float("nan"),
            "final_e_log_q": float(np.mean([b for _, b in last])) if last else float("nan"),
            "final_bound": float(-np.mean(self.loss_history[-50:])) if self.loss_history else float("nan"),
            **held,
        }
        if pca_kept is not None:
            self.report["pca_variance_kept"] = pca_kept

    def _fit_pca(self) -> float | None:
        """Fit the fixed embedding (``encoder="pca"``) to ``pca_frames`` frames of reset states, drawn by their own
        seeded sampler, once: a resumed model already carries it. Returns the fraction of the frames' variance kept
        (None when there is nothing to fit)."""
        from empbench.learning.nn import PCAEncoder

        enc = self.model.encoder
        if not isinstance(enc, PCAEncoder) or bool(enc.fitted):
            return None
        frames = ChannelSampler(self.scene, self.preset.pca_frames, windows_per_reset=1, pixels=True,
                                seed=self.seed + 104_729)
        try:
            x = enc.prep(self._tensor(frames.start_observation()))
        finally:
            frames.close()
        return enc.fit(x)

    @torch.no_grad()
    def heldout_bound(self, n: int) -> dict[str, float]:
        """The Monte Carlo bound on ``n`` fresh tuples, each from a new reset-distribution start (one window per
        reset), next to the amortised estimate H + c at the same starts. Seeded apart from training."""
        self.model.eval()
        sampler = ChannelSampler(self.scene, min(n, self.preset.eval_chunk), windows_per_reset=1,
                                 pixels=self.observation == "pixels", seed=self.seed + 7919)
        mc, am, _ent = [], [], []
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
        self.model.eval()
        obs = batch.pixels if self.observation == "pixels" else batch.states
        hs, cs = np.empty(len(obs)), np.empty(len(obs))
        with torch.inference_mode():  # no autograd bookkeeping at all (no_grad still tracks versions)
            for s in range(0, len(obs), self.preset.eval_chunk):
                h, c = self.model.bound_at(self._tensor(obs[s:s + self.preset.eval_chunk]))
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
        return {"generator": self.generator.get_state()}

    def _save_training(self, path: Path, sampler: ChannelSampler, seconds: float) -> None:
        arrays, smeta = sampler.state_dict()
        extra = {f"sampler_{k}": v for k, v in smeta.items()}
        extra.update(train_seconds=repr(seconds), loss_history=json.dumps(self.loss_history),
                     term_history=json.dumps(self.term_history))
        self.save_checkpoint(path, extra=extra, tensors={f"sampler/{k}": torch.from_numpy(np.ascontiguousarray(v))
                                                         for k, v in arrays.items()})

    def _load_extra(self, tensors: dict[str, Any], meta: dict[str, str], *,
                    sampler: ChannelSampler | None = None) -> None:
        """The generator; with ``sampler`` (and a training checkpoint) also the envs' states and random stream, so
        training resumes exactly."""
        if "generator" in tensors:
            self.generator.set_state(tensors["generator"])
        if sampler is not None and "sampler_rng" in meta:
            arrays = {k.removeprefix("sampler/"): v.numpy() for k, v in tensors.items() if k.startswith("sampler/")}
            sampler.load_state_dict(arrays, {k.removeprefix("sampler_"): v for k, v in meta.items()
                                             if k.startswith("sampler_")})
            self.loss_history = json.loads(meta.get("loss_history", "[]"))
            self.term_history = [tuple(x) for x in json.loads(meta.get("term_history", "[]"))]
