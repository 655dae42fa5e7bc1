"""Networks of the variational estimator: observation encoders, the source omega(u|s), the planning distribution
q(u|s,s') and a critic c(s) ~ E_{u~omega, s'}[log q(u|s,s')] (parametrised through the whole bound).

Distributions live in the pre-squash space u in R^{k*nu}; the executed action sequence is
a = mid + half * tanh(u), a bijection onto the open action box, so I(u; s') = I(a; s') and the box constraint
holds by construction. omega and q are full-covariance Gaussians (mean and Cholesky factor from an MLP). A
full-covariance Gaussian is an autoregressive linear-Gaussian model over the k*nu components conditioned on
the exact sampled values, never on an argmax: there is no autoregressive sampling step to get wrong.

The pixel encoders are the latent estimator's, shared through the core (:class:`empbench.learning.nn.PixelEncoder`, or
the fixed :class:`empbench.learning.nn.PCAEncoder` with ``encoder="pca"``).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from empbench.learning.nn import PCAEncoder, PixelEncoder, StateFeatures, mlp
from empbench_variational.presets import Preset

LOG_2PI = math.log(2 * math.pi)


class Gaussian:
    """A batch of full-covariance Gaussians N(mean, L L^T) in R^D: log densities, entropies, samples."""

    def __init__(self, mean: torch.Tensor, tril: torch.Tensor) -> None:
        self.mean, self.tril = mean, tril

    @property
    def dim(self) -> int:
        return int(self.mean.shape[-1])

    def log_diag(self) -> torch.Tensor:
        return torch.log(torch.diagonal(self.tril, dim1=-2, dim2=-1))

    def entropy(self) -> torch.Tensor:
        """(B,) differential entropy in nats: D/2 ln(2 pi e) + sum ln diag L."""
        return 0.5 * self.dim * (LOG_2PI + 1.0) + self.log_diag().sum(-1)

    def log_prob(self, u: torch.Tensor) -> torch.Tensor:
        """(B,) log density of u (B, D) in nats."""
        w = torch.linalg.solve_triangular(self.tril, (u - self.mean).unsqueeze(-1), upper=False).squeeze(-1)
        return -0.5 * (w.pow(2).sum(-1) + self.dim * LOG_2PI) - self.log_diag().sum(-1)

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        eps = torch.randn(self.mean.shape, generator=generator, dtype=self.mean.dtype, device=self.mean.device)
        return self.mean + (self.tril @ eps.unsqueeze(-1)).squeeze(-1)


class GaussianHead(nn.Module):
    """MLP features -> Gaussian over R^D (mean, Cholesky factor with clamped log-diagonal)."""

    def __init__(self, d_in: int, hidden: tuple[int, ...], dim: int, *, init_std: float, log_std_min: float,
                 log_std_max: float, init_scale: float = 0.01) -> None:
        super().__init__()
        self.dim = dim
        self.n_tril = dim * (dim + 1) // 2
        self.net = mlp([d_in, *hidden, dim + self.n_tril])
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        with torch.no_grad():  # start near N(0, init_std^2 I)
            last.weight.mul_(init_scale)
            last.bias.zero_()
        self.register_buffer("tril_idx", torch.tril_indices(dim, dim))
        self.register_buffer("diag_pos", torch.tensor([i * (i + 1) // 2 + i for i in range(dim)]))
        self.log_init = math.log(init_std)
        self.lo, self.hi = log_std_min, log_std_max

    def forward(self, h: torch.Tensor) -> Gaussian:
        out = self.net(h)
        mean, v = out[:, :self.dim], out[:, self.dim:]
        log_d = (v[:, self.diag_pos] + self.log_init).clamp(self.lo, self.hi)
        v = v.index_copy(1, self.diag_pos, torch.exp(log_d))
        tril = torch.zeros(len(h), self.dim, self.dim, dtype=h.dtype, device=h.device)
        tril[:, self.tril_idx[0], self.tril_idx[1]] = v
        return Gaussian(mean, tril)


class VariationalModel(nn.Module):
    """enc(S) -> z; omega(u|z) (on a stop-gradient z), critic c(z) and q(u|z, e(S, S')) train the encoders.

    ``observation="pixels"``: S and S' are uint8 frames; z from a CNN of S, e from a second CNN of S and S' - S
    stacked along the channels (q is an inverse-dynamics model).
    ``observation="state"``: S is the raw state (cos/sin of angles, scaled otherwise); S' is the observed end
    point as a displacement in the declared scaled coordinates, standardised by ``end_scale``.
    """

    def __init__(self, p: Preset, *, observation: str, action_dim: int, action_low: np.ndarray,
                 action_high: np.ndarray, obs_shape: tuple[int, ...] | None = None,
                 state_features: StateFeatures | None = None, state_dim: int | None = None) -> None:
        super().__init__()
        self.p = p
        self.observation = observation
        self.action_dim = action_dim
        if observation == "pixels":
            h, w, c = obs_shape  # type: ignore[misc]
            if h != w:
                raise ValueError(f"square frames expected, got {obs_shape}")
            if p.encoder == "cnn":
                self.encoder: nn.Module = PixelEncoder(p, c, h)
                # q is an inverse model: one CNN sees S and the difference S' - S stacked along the channels
                self.end_encoder: nn.Module = PixelEncoder(p, 2 * c, h)
            elif p.encoder == "pca":
                self.encoder = PCAEncoder(p, c, h)
                # q sees the displacement of the fixed code, standardised, as the state variant sees the state's
                self.end_encoder = mlp([p.d_z, *p.state_hidden, p.d_z])
                self.register_buffer("end_scale", torch.ones(p.d_z))
            else:
                raise ValueError(f"encoder must be 'cnn' or 'pca'; got {p.encoder!r}")
            d_end = p.d_z
        elif observation == "state":
            assert state_features is not None and state_dim is not None
            self.features = state_features
            self.encoder = mlp([state_features.dim, *p.state_hidden, p.d_z])
            self.end_encoder = mlp([state_dim, *p.state_hidden, p.d_z])
            self.register_buffer("end_scale", torch.ones(state_dim))
            d_end = p.d_z
        else:
            raise ValueError(f"observation must be 'pixels' or 'state', got {observation!r}")
        kw = dict(init_std=p.init_std, log_std_min=p.log_std_min, log_std_max=p.log_std_max)
        self.omega_head = GaussianHead(p.d_z, p.hidden, action_dim, **kw)
        self.q_head = GaussianHead(p.d_z + d_end, p.hidden, action_dim, init_scale=p.q_init_scale, **kw)
        self.critic = mlp([p.d_z, *p.hidden, 1])
        lo = torch.as_tensor(np.asarray(action_low, dtype=np.float32))
        hi = torch.as_tensor(np.asarray(action_high, dtype=np.float32))
        k = action_dim // len(lo)
        self.register_buffer("act_mid", ((hi + lo) / 2).repeat(k))
        self.register_buffer("act_half", ((hi - lo) / 2).repeat(k))
        self.register_buffer("steps_done", torch.tensor(0, dtype=torch.int64))

    # ------------------------------------------------------------------------------------------ parts
    def prep(self, obs: torch.Tensor) -> torch.Tensor:
        """A raw start observation batch -> the encoder's input."""
        if self.observation == "pixels":
            return self.encoder.prep(obs)
        return self.features(obs)

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """Start observations (uint8 frames or raw states) -> z (B, d_z)."""
        return self.encoder(self.prep(obs))

    def encode_end(self, x_start: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
        """The prepared start observation and the end observation (uint8 frames, or scaled displacements)
        -> e (B, d_z), q's view of the end point."""
        return self.end_encoder(self.end_features(x_start, end))

    def end_features(self, x_start: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
        """The end encoder's input: S and S' - S stacked (CNN), or the standardised displacement of the fixed code
        (PCA) or of the scaled state."""
        if self.observation == "pixels":
            x_end = self.encoder.prep(end)
            if self.p.encoder == "pca":
                return (self.encoder(x_end) - self.encoder(x_start)) / self.end_scale
            return torch.cat([x_start, x_end - x_start], dim=1)
        return end.float() / self.end_scale

    @property
    def has_end_scale(self) -> bool:
        """Whether the end point is standardised by a data-dependent scale (set from the first training batch)."""
        return hasattr(self, "end_scale")

    @torch.no_grad()
    def set_end_scale(self, x_start: torch.Tensor, end: torch.Tensor, floor: float) -> None:
        """Set ``end_scale`` to the per-dimension std of the raw end features of one batch (at least ``floor``)."""
        self.end_scale.fill_(1.0)
        self.end_scale.copy_(self.end_features(x_start, end).float().std(0).clamp_min(floor))

    def omega(self, z: torch.Tensor) -> Gaussian:
        """The source omega(u|s) (the encoder gets no gradient from it)."""
        return self.omega_head(z.detach())

    def value(self, z: torch.Tensor, omega: Gaussian | None = None) -> torch.Tensor:
        """The critic c(s) ~ E[log q(u|s,s')] under omega (its loss also trains the start encoder).

        The network's output r(s) regresses the whole bound H + E log q (which starts near 0, where r starts);
        c(s) = r(s) - H(omega(.|s)) with H held fixed, so H + c = r."""
        omega = omega if omega is not None else self.omega(z)
        return self.critic(z).squeeze(-1) - omega.entropy().detach()

    def q(self, z: torch.Tensor, e_end: torch.Tensor) -> Gaussian:
        return self.q_head(torch.cat([z, e_end], dim=-1))

    def squash(self, u: torch.Tensor) -> torch.Tensor:
        """Pre-squash u (B, k*nu) -> the executed action sequence a in the declared box."""
        return self.act_mid + self.act_half * torch.tanh(u)

    @torch.no_grad()
    def bound_at(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(H(omega(.|s)), c(s)) for start observations: the two terms of the trained bound at s, nats."""
        z = self.encode(obs)
        omega = self.omega(z)
        return omega.entropy(), self.value(z, omega)
