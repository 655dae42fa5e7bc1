"""Networks and the InfoNCE bound of the contrastive estimator, on already-embedded tensors.

A *set* is one start s with K action sequences a_1..a_K drawn from the source and their observed end points
y_1..y_K (the channel's noisy outputs). The critic scores every pairing in the set,

    S[i, j] = f(s, a_j, y_i) = phi(s, y_i) . psi(s, a_j) + b(s, a_j)            (a separable critic)

and the InfoNCE lower bound on the conditional information at s is

    B(s) = log K + 1/K sum_i [ S[i, i] - log sum_j exp S[i, j] ]   <=   I(a; y | s),   and   B(s) <= log K,

because the negatives a_j (j != i) are independent draws from the same source at the *same* start: the bound is on
I(a; s' | s), not on I(a, s; s'). Every term S[i, i] - logsumexp_j S[i, j] is <= 0, so B(s) <= log K holds for any
critic, trained or not. The separable form costs two tower evaluations per sequence (not K per sequence) and K x K
dot products; the optimal critic log p(y | s, a) + c(s, y) is separable whenever the end point is linear in what
phi sees and the noise is Gaussian (log p = y . mu/sigma^2 - |mu|^2/(2 sigma^2) + c(y)): b(s, a) is the -|mu|^2
term, which is why psi has one output more than phi.

``critic="gaussian"`` is the same separable family with phi fixed to the identity: psi(s, a) = mu(s, a) predicts
the (standardised) end feature and f = y . W mu - |mu|^2_W / 2 with a learned diagonal precision W, i.e.
-|y - mu|^2_W / 2 up to a term in y alone. It is the optimal critic when the end feature is the state plus
Gaussian noise, and it has far fewer ways to memorise the training sets (the pixel estimator's default).

An amortised head c(s) regresses the per-set bound B(s) (held fixed), so evaluation reads only the start's
observation. Everything here takes float tensors: the estimator embeds states or frames before they get here, and
the tests feed a linear-Gaussian channel straight in.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
from torch import nn

from empbench.learning.nn import mlp
from empbench.learning.training import StepLoop


@dataclasses.dataclass
class SetTensors:
    """``x`` (N, d_s) start features; ``a`` (N, K, d_a) action sequences (flattened, in actuator units); ``y``
    (N, K, d_y) end features (raw; the model standardises them by its ``end_scale``)."""

    x: torch.Tensor
    a: torch.Tensor
    y: torch.Tensor

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def per_start(self) -> int:
        return int(self.a.shape[1])

    def take(self, idx: torch.Tensor) -> SetTensors:
        return SetTensors(self.x[idx], self.a[idx], self.y[idx])


CRITICS = ("separable", "gaussian", "linear")


def infonce(scores: torch.Tensor) -> torch.Tensor:
    """(B, K, K) scores S[b, i, j] = f(s_b, a_j, y_i) -> (B,) InfoNCE bounds in nats, each <= log K."""
    k = scores.shape[-1]
    diag = torch.diagonal(scores, dim1=-2, dim2=-1)
    return math.log(k) + (diag - torch.logsumexp(scores, dim=-1)).mean(-1)


class ContrastiveModel(nn.Module):
    """The separable critic (towers ``phi`` and ``psi``) and the amortised head ``c`` (see module docstring).

    ``action_low``/``action_high`` (per actuator) map each action to [-1, 1] before psi; ``end_scale`` (set from the
    training data by :meth:`set_end_scale`) standardises the end features."""

    act_mid: torch.Tensor  # buffers (annotated: torch types them as Tensor | Module)
    act_half: torch.Tensor
    end_scale: torch.Tensor
    steps_done: torch.Tensor

    def __init__(self, *, start_dim: int, action_dim: int, end_dim: int, hidden: tuple[int, ...], d_critic: int,
                 action_low: np.ndarray, action_high: np.ndarray,
                 critic: str = "separable") -> None:
        super().__init__()
        if critic not in CRITICS:
            raise ValueError(f"critic must be one of {CRITICS}, got {critic!r}")
        self.critic = critic
        if critic == "separable":
            self.psi = mlp([start_dim + action_dim, *hidden, d_critic + 1])
            self.phi = mlp([start_dim + end_dim, *hidden, d_critic])
        elif critic == "gaussian":  # psi predicts the end feature, phi is the identity, a learned diagonal precision
            self.psi = mlp([start_dim + action_dim, *hidden, end_dim])
            self.log_precision = nn.Parameter(torch.zeros(end_dim))
        else:  # "linear": the same, with mu(s, a) = A(s) a + m(s), linear in the actions (the latent's A(z) b form)
            self.psi = mlp([start_dim, *hidden, end_dim * (action_dim + 1)])
            self.log_precision = nn.Parameter(torch.zeros(end_dim))
        self.end_dim, self.action_dim = end_dim, action_dim
        self.head = mlp([start_dim, *hidden, 1])
        lo = torch.as_tensor(np.asarray(action_low, dtype=np.float32))
        hi = torch.as_tensor(np.asarray(action_high, dtype=np.float32))
        reps = action_dim // len(lo)
        self.register_buffer("act_mid", ((hi + lo) / 2).repeat(reps))
        self.register_buffer("act_half", ((hi - lo) / 2).repeat(reps))
        self.register_buffer("end_scale", torch.ones(end_dim))
        self.register_buffer("steps_done", torch.tensor(0, dtype=torch.int64))

    @torch.no_grad()
    def set_end_scale(self, y: torch.Tensor, floor: float) -> None:
        """Standardise end features by their per-dimension std over all training sets (at least ``floor``)."""
        self.end_scale.copy_(y.reshape(-1, y.shape[-1]).float().std(0).clamp_min(floor))

    def scores(self, x: torch.Tensor, a: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """x (B, d_s), a (B, K, d_a), y (B, K, d_y) -> S (B, K, K), S[b, i, j] = f(s_b, a_j, y_i)."""
        b, k = a.shape[:2]
        xs = x[:, None, :].expand(b, k, x.shape[-1])
        u = (a - self.act_mid) / self.act_half
        if self.critic == "linear":
            am = self.psi(x).view(b, self.end_dim, self.action_dim + 1)
            psi = (u @ am[..., :-1].transpose(1, 2)) + am[..., -1].unsqueeze(1)   # (B, K, d_y)
        else:
            psi = self.psi(torch.cat([xs, u], dim=-1))
        if self.critic != "separable":  # -1/2 |y - mu(s, a)|^2_W, less its y-only term (cancels in the softmax)
            w = torch.exp(self.log_precision)
            yw = (y / self.end_scale) * w
            return yw @ psi.transpose(1, 2) - 0.5 * (psi.pow(2) * w).sum(-1).unsqueeze(1)
        phi = self.phi(torch.cat([xs, y / self.end_scale], dim=-1))
        return phi @ psi[..., :-1].transpose(1, 2) + psi[..., -1].unsqueeze(1)

    def bound(self, sets: SetTensors) -> torch.Tensor:
        """(B,) InfoNCE bound per set, nats."""
        return infonce(self.scores(sets.x, sets.a, sets.y))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """The amortised head c(s), (B,) nats (unclipped)."""
        return self.head(x).squeeze(-1)


def train_step(model: ContrastiveModel, optimizer: torch.optim.Optimizer, batch: SetTensors, *,
               grad_clip: float) -> tuple[float, float]:
    """One step: maximise the mean bound over the batch's sets (critic) and regress c(s) on each set's bound
    (head, the bound held fixed). Returns (mean bound, head loss)."""
    bound = model.bound(batch)
    head_loss = (model.value(batch.x) - bound.detach()).pow(2).mean()
    loss = -bound.mean() + head_loss
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    optimizer.step()
    model.steps_done.add_(1)
    return float(bound.mean().detach()), float(head_loss.detach())


def batch_step(model: ContrastiveModel, optimizer: torch.optim.Optimizer, data: SetTensors, *, batch_starts: int,
               generator: torch.Generator, grad_clip: float) -> dict[str, float]:
    """One training step on ``batch_starts`` sets drawn (with replacement) from ``generator``; a non-finite bound or
    head loss is refused naming the step. Returns the step's mean ``bound`` and ``head_loss``."""
    idx = torch.randint(0, len(data), (batch_starts,), generator=generator)
    bound, head_loss = train_step(model, optimizer, data.take(idx.to(data.x.device)), grad_clip=grad_clip)
    if not (math.isfinite(bound) and math.isfinite(head_loss)):
        raise FloatingPointError(f"contrastive: the bound became non-finite at step {int(model.steps_done)} "
                                 f"(bound {bound}, head loss {head_loss})")
    return {"bound": bound, "head_loss": head_loss}


def train(model: ContrastiveModel, optimizer: torch.optim.Optimizer, data: SetTensors, *, steps: int,
          batch_starts: int, generator: torch.Generator, grad_clip: float) -> list[float]:
    """Train from ``model.steps_done`` up to ``steps`` with :func:`batch_step` (through the training base's
    :class:`~empbench.learning.training.StepLoop`); returns the mean training bound of each step taken."""
    history: list[float] = []

    def step(i: int) -> dict[str, float]:
        terms = batch_step(model, optimizer, data, batch_starts=batch_starts, generator=generator,
                           grad_clip=grad_clip)
        history.append(terms["bound"])
        return terms

    model.train()
    StepLoop(name="contrastive", steps=steps, prefix="contrastive", loss_key="bound").run(int(model.steps_done), step)
    model.eval()
    return history


@torch.no_grad()
def set_bounds(model: ContrastiveModel, data: SetTensors, chunk: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """(per-set InfoNCE bound, amortised c(s)) over every set of ``data``, float64 numpy, nats."""
    model.eval()
    bounds, values = [], []
    for s in range(0, len(data), chunk):
        part = data.take(torch.arange(s, min(s + chunk, len(data)), device=data.x.device))
        bounds.append(model.bound(part).double().cpu().numpy())
        values.append(model.value(part.x).double().cpu().numpy())
    return np.concatenate(bounds), np.concatenate(values)
