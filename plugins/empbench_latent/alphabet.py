"""The latent estimator's alphabet readout: a transition head nonlinear in the actions, and the capacity of its
predictions over the scene's action alphabet by Gaussian-mixture Blahut-Arimoto (``readout="alphabet"``).

The paper's model z' = A(z) b + c(z) is linear in the action code at each state, so water-filling on A(z) measures
the outcome's mean slope. Where walls clip the outcome (the double tunnel) that slope is not what the reference
counts: how many distinguishable end points the alphabet reaches. The head

    z_{t+k} = z_t + s * g([z_t / s, a]),   a = the k-step action sequence scaled to [-1, 1],

an MLP g with smooth (SiLU) units and s the codes' standard deviation, is trained on the frozen encoder's codes
after the paper's training (the encoder, and so the metric the capacity is read in, stays the one that training
fixed). At a state the head predicts the code of every alphabet sequence. The empowerment is the capacity of the
channel a -> pred(z, a) + sqrt(noise) * eps over those inputs, eps ~ N(0, I), where ``noise`` is the preset's latent
noise VARIANCE. The figure is, by default (``alphabet_value="lower"``), the certified lower bound of
:func:`empbench.maths.channel.gaussian_mixture_capacity` (its pairwise-distance bound at the Blahut-Arimoto input
distribution), deterministic and certified; the upper bound is returned beside it. In 64 latent dimensions I(q)
itself has no quadrature: ``alphabet_value="mc"`` estimates it by Monte Carlo with a fixed draw
(:func:`alphabet_information`), closer to the channel's own capacity where the bound is loose, at some cost in
speed and a Monte Carlo error of its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

from empbench.learning.nn import mlp
from empbench.maths import alphabets
from empbench.maths.channel import gaussian_mixture_capacity

READOUTS = ("water-filling", "alphabet")
# the alphabet head: one map of the whole sequence, one control step composed, or that step affine in its action
HEADS = ("k-step", "one-step", "control-affine")
VALUES = ("lower", "mc")  # what the alphabet readout reports: the certified lower bound, or I(q) by Monte Carlo


def readout_alphabet(scene: Any, levels: int, max_sequences: int | None) -> np.ndarray:
    """The alphabet the readout enumerates, flattened (M, k*nu): the scene's with ``levels`` per actuator, and with
    ``max_sequences`` each action held for the fewest steps that keep it within that many sequences (the same rule on
    every scene; the scene's own hold where it already fits)."""
    if max_sequences is not None:
        hold = scene.spec.alphabet_hold
        while hold < scene.horizon and alphabets.sequence_count(scene.with_channel(alphabet_hold=hold),
                                                                levels) > max_sequences:
            hold += 1
        scene = scene.with_channel(alphabet_hold=hold) if hold != scene.spec.alphabet_hold else scene
    return alphabets.action_alphabet(scene, levels).reshape(-1, scene.action_dim)


class AlphabetHead(nn.Module):
    """z (B, d_z), scaled actions a (B, k*nu) -> the predicted code z + s * g([z / s, a]) (B, d_z)."""

    scale: torch.Tensor  # buffers (annotated: torch types them as Tensor | Module)
    steps_done: torch.Tensor

    def __init__(self, d_z: int, action_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(self.widths(d_z, action_dim, hidden), act="silu")
        self.register_buffer("scale", torch.tensor(1.0))  # the codes' std, set when training starts
        self.register_buffer("steps_done", torch.tensor(0, dtype=torch.int64))

    @staticmethod
    def widths(d_z: int, action_dim: int, hidden: tuple[int, ...]) -> list[int]:
        """The MLP g's layer widths: codes and actions in, a code's change out."""
        return [d_z + action_dim, *hidden, d_z]

    def forward(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return z + self.scale * self.net(torch.cat([z / self.scale, a], dim=-1))

    def relative_error(self, z_t: torch.Tensor, a: torch.Tensor, z_tk: torch.Tensor) -> float:
        """Mean squared error of the predicted k-step change over the variance of the true one (held-out data)."""
        with torch.no_grad():
            move = z_tk - z_t
            err = (self(z_t, a) - z_tk).pow(2).mean()
            return float(err / move.var(0).mean().clamp_min(1e-12))


class OneStepHead(AlphabetHead):
    """One control step, z_{t+1} = z_t + s * g([z_t / s, a_t]) with a_t one step's scaled action (nu,), composed over
    the k steps of a sequence: the same interface as :class:`AlphabetHead` (codes and a scaled sequence (B, k*nu) to
    the predicted end code), so that it trains with :func:`fit_head` (its loss is the composed prediction's error at
    the sequence's end) and reads out with :func:`alphabet_capacity`. One step's map is simpler than the whole
    sequence's, and the composition carries it through the horizon."""

    def __init__(self, d_z: int, action_dim: int, hidden: tuple[int, ...], *, nu: int) -> None:
        if action_dim % nu:
            raise ValueError(f"a sequence of {action_dim} action values is not whole steps of {nu} actuator(s)")
        super().__init__(d_z, nu, hidden)
        self.nu = nu

    def step(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """One control step: codes (B, d_z), one step's scaled actions (B, nu) -> the next codes."""
        return z + self.scale * self.net(torch.cat([z / self.scale, a], dim=-1))

    def forward(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        for step in a.reshape(len(a), -1, self.nu).unbind(dim=1):
            z = self.step(z, step)
        return z

    def predict_alphabet(self, z: torch.Tensor, alphabet: torch.Tensor) -> torch.Tensor:
        """The end codes (n, M, d_z) of every sequence of ``alphabet`` (M, k*nu) from every code of ``z`` (n, d_z),
        each distinct prefix stepped once (a held alphabet shares most of them): the same values as :meth:`forward`
        on every (code, sequence) pair."""
        steps = alphabet.reshape(len(alphabet), -1, self.nu)
        n, (m, k, _) = len(z), steps.shape
        codes = z[:, None]  # (n, P, d): the codes after the distinct prefixes so far (P = 1: the empty one)
        parent = torch.zeros(m, dtype=torch.long, device=z.device)  # each sequence's prefix among those
        for t in range(k):
            keys = torch.cat([parent[:, None].to(steps.dtype), steps[:, t]], dim=1)
            uniq, inverse = torch.unique(keys, dim=0, return_inverse=True)
            first = torch.zeros(len(uniq), dtype=torch.long, device=z.device).scatter_(
                0, inverse, torch.arange(m, device=z.device))
            prev = codes[:, parent[first]].reshape(-1, codes.shape[-1])  # (n * P', d)
            codes = self.step(prev, steps[first, t].repeat(n, 1)).reshape(n, len(uniq), -1)
            parent = inverse
        return codes[:, parent]


class ControlAffineHead(OneStepHead):
    """One control step affine in its action, z_{t+1} = z_t + s * (f(z_t / s) + G(z_t / s) a_t), f and the d_z x nu
    matrix G one MLP's outputs, composed over the k steps like :class:`OneStepHead`. MuJoCo's actuators enter the
    equations of motion linearly, so over one short step the code's change is close to affine in the action, and the
    head need not learn that form from data. Across the k steps the outcome stays nonlinear in the sequence (G
    depends on the state)."""

    @staticmethod
    def widths(d_z: int, action_dim: int, hidden: tuple[int, ...]) -> list[int]:
        return [d_z, *hidden, d_z * (1 + action_dim)]  # action_dim is nu here: the drift and G's columns

    def step(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        out = self.net(z / self.scale).reshape(len(z), 1 + self.nu, -1)  # (B, 1 + nu, d_z)
        return z + self.scale * (out[:, 0] + torch.einsum("bn,bnd->bd", a, out[:, 1:]))


def fit_head(head: AlphabetHead, z_t: torch.Tensor, a: torch.Tensor, z_tk: torch.Tensor, *, steps: int, batch: int,
             lr: float, rng: np.random.Generator, on_step: Callable[[int, float], None] | None = None) -> list[float]:
    """Train the head from its current weights for ``steps`` steps of ``batch`` windows drawn from ``rng`` (Adam,
    cosine decay from ``lr``) on codes z_t -> z_tk under scaled actions a; sets ``head.scale`` to the std of z_t
    first. Returns the losses (mean squared error of the change, in units of the scale)."""
    if steps < 1 or batch < 1:
        raise ValueError(f"the alphabet head needs steps >= 1 and batch >= 1; got steps={steps}, batch={batch}")
    head.scale.fill_(float(z_t.std()))
    opt = torch.optim.Adam(head.net.parameters(), lr=lr)
    n = len(z_t)
    losses: list[float] = []
    head.train()
    for step in range(steps):
        for group in opt.param_groups:
            group["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * step / steps))
        idx = torch.from_numpy(rng.integers(0, n, batch))
        pred = head(z_t[idx], a[idx])
        loss = ((pred - z_tk[idx]) / head.scale).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        value = float(loss.detach())
        if not math.isfinite(value):
            raise FloatingPointError(f"the alphabet head's training loss became {value} at step {step + 1}")
        losses.append(value)
        if on_step is not None:
            on_step(step + 1, value)
    head.steps_done.fill_(steps)
    head.eval()
    return losses


def alphabet_capacity(predict: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], z: torch.Tensor,
                      alphabet: torch.Tensor, noise: float, *, tol: float,
                      states_per_solve: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Certified (lower, upper) capacity bounds in nats of a -> predict(z, a) + N(0, noise I) over the scaled action
    ``alphabet`` (M, k*nu), for each code of ``z`` (n, d_z); ``noise`` is a variance; ``predict`` maps batches of
    codes and scaled action sequences to predicted codes (a head, or the model's prediction through one; a head with
    ``predict_alphabet`` gives all the alphabet's end codes at once). Solved
    ``states_per_solve`` states at a time (each state's bounds depend on its own means only)."""
    lower, upper, _ = _mixture_readout(predict, z, alphabet, noise, tol=tol, mc_samples=None,
                                       states_per_solve=states_per_solve)
    return lower, upper


def alphabet_information(predict: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], z: torch.Tensor,
                         alphabet: torch.Tensor, noise: float, *, tol: float, mc_samples: int,
                         states_per_solve: int = 16) -> np.ndarray:
    """The same channel's information I(q) in nats at the Blahut-Arimoto input distribution q, by Monte Carlo with
    ``mc_samples`` noise draws per input (common random numbers: one fixed draw shared by every state), clipped into
    the certified bracket of :func:`alphabet_capacity` (:func:`empbench.maths.channel.gaussian_mixture_capacity`'s
    ``value``). It is closer to the channel's capacity than the lower bound, which is loose where outcomes half
    overlap, and it is deterministic, but it carries Monte Carlo error of its own."""
    if mc_samples < 1:
        raise ValueError(f"the readout's Monte Carlo needs mc_samples >= 1; got {mc_samples!r}")
    return _mixture_readout(predict, z, alphabet, noise, tol=tol, mc_samples=mc_samples,
                            states_per_solve=states_per_solve)[2]


def _mixture_readout(predict: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], z: torch.Tensor,
                     alphabet: torch.Tensor, noise: float, *, tol: float, mc_samples: int | None,
                     states_per_solve: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, value) of the predicted outcomes' mixture channel, ``states_per_solve`` states at a time."""
    if not noise > 0:
        raise ValueError(f"the latent noise variance must be positive; got {noise!r}")
    sigma = math.sqrt(noise)  # the mixture's noise is a standard deviation
    m = len(alphabet)
    lower, upper, value = np.zeros(len(z)), np.zeros(len(z)), np.zeros(len(z))
    by_prefix = getattr(predict, "predict_alphabet", None)  # a one-step head steps each distinct prefix once
    with torch.inference_mode():
        every = by_prefix(z, alphabet) if by_prefix is not None else None  # all states' end codes in one pass
        for s in range(0, len(z), states_per_solve):
            zc = z[s:s + states_per_solve]
            if every is not None:
                means = every[s:s + states_per_solve]
            else:
                means = predict(zc.repeat_interleave(m, 0), alphabet.repeat(len(zc), 1)).reshape(len(zc), m, -1)
            res = gaussian_mixture_capacity(means.double().cpu().numpy(), sigma, tol=tol, mc_samples=mc_samples)
            sl = slice(s, s + len(zc))
            lower[sl], upper[sl], value[sl] = res.lower, res.upper, res.value
    return lower, upper, value
