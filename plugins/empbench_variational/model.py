"""Networks of the variational estimator: observation encoders, the source omega(u|s), the planning distribution
q(u|s,s') and a critic c(s) ~ E_{u~omega, s'}[log q(u|s,s')] (parametrised through the whole bound).

Distributions live in the pre-squash space u in R^{k*nu}; the executed action sequence is
a = mid + half * tanh(u), a bijection onto the open action box, so I(u; s') = I(a; s') and the box constraint
holds by construction. omega and q are full-covariance Gaussians (mean and Cholesky factor from an MLP). A
full-covariance Gaussian is an autoregressive linear-Gaussian model over the k*nu components conditioned on
the exact sampled values, never on an argmax: there is no autoregressive sampling step to get wrong.

The pixel CNN is the core's (:class:`empbench.learning.nn.PixelEncoder`); a frozen encoder's codes (``encoder="pca"``
and any registered one) come from :mod:`empbench.running.encoders`.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from empbench.learning.nn import PixelEncoder, mlp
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

    tril_idx: torch.Tensor  # buffers (annotated: torch types them as Tensor | Module)
    diag_pos: torch.Tensor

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

    ``representation="cnn"``: S and S' are uint8 frames; z from a CNN of S, e from a second CNN of S and S' - S
    stacked along the channels (q is an inverse-dynamics model).
    ``representation="codes"``: S and S' arrive as a frozen encoder's codes (``code_dim`` wide); z is the start's
    code, and q sees the displacement of the code, standardised by ``end_scale``.
    ``representation="state"``: S arrives as the state's features (``code_dim`` wide), z from an MLP of them; S' is
    the observed end point as a displacement in the declared scaled coordinates, standardised by ``end_scale``.
    """

    steps_done: torch.Tensor  # buffers (annotated: torch types them as Tensor | Module)
    end_scale: torch.Tensor
    act_mid: torch.Tensor
    act_half: torch.Tensor

    def __init__(self, p: Preset, *, representation: str, action_dim: int, action_low: np.ndarray,
                 action_high: np.ndarray, obs_shape: tuple[int, ...] | None = None, code_dim: int | None = None,
                 state_dim: int | None = None) -> None:
        super().__init__()
        self.p = p
        self.representation = representation
        self.action_dim = action_dim
        d_z = p.d_z
        if representation == "cnn":
            assert obs_shape is not None
            h, w, c = obs_shape
            if h != w:
                raise ValueError(f"square frames expected, got {obs_shape}")
            self.encoder: nn.Module = PixelEncoder(p, c, h)
            # q is an inverse model: one CNN sees S and the difference S' - S stacked along the channels
            self.end_encoder: nn.Module = PixelEncoder(p, 2 * c, h)
        elif representation == "codes":
            assert code_dim is not None
            d_z = code_dim
            self.encoder = nn.Identity()
            # q sees the displacement of the fixed code, standardised, as the state variant sees the state's
            self.end_encoder = mlp([code_dim, *p.state_hidden, code_dim])
            self.register_buffer("end_scale", torch.ones(code_dim))
        elif representation == "state":
            assert code_dim is not None and state_dim is not None
            self.encoder = mlp([code_dim, *p.state_hidden, d_z])
            self.end_encoder = mlp([state_dim, *p.state_hidden, d_z])
            self.register_buffer("end_scale", torch.ones(state_dim))
        else:
            raise ValueError(f"representation must be 'cnn', 'codes' or 'state', got {representation!r}")
        kw = dict(init_std=p.init_std, log_std_min=p.log_std_min, log_std_max=p.log_std_max)
        self.omega_head = GaussianHead(d_z, p.hidden, action_dim, **kw)
        self.q_head = GaussianHead(2 * d_z, p.hidden, action_dim, init_scale=p.q_init_scale, **kw)
        self.critic = mlp([d_z, *p.hidden, 1])
        lo = torch.as_tensor(np.asarray(action_low, dtype=np.float32))
        hi = torch.as_tensor(np.asarray(action_high, dtype=np.float32))
        k = action_dim // len(lo)
        self.register_buffer("act_mid", ((hi + lo) / 2).repeat(k))
        self.register_buffer("act_half", ((hi - lo) / 2).repeat(k))
        self.register_buffer("steps_done", torch.tensor(0, dtype=torch.int64))

    # ------------------------------------------------------------------------------------------ parts
    def prep(self, obs: torch.Tensor) -> torch.Tensor:
        """A start observation batch (uint8 frames for the CNN; codes or features otherwise) -> the encoder's input."""
        return self.encoder.prep(obs) if isinstance(self.encoder, PixelEncoder) else obs

    def encode_end(self, x_start: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
        """The prepared start observation and the end observation (uint8 frames, codes, or scaled displacements)
        -> e (B, d_z), q's view of the end point."""
        return self.end_encoder(self.end_features(x_start, end))

    def end_features(self, x_start: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
        """The end encoder's input: S and S' - S stacked (CNN), or the standardised displacement of the code or of
        the scaled state."""
        if isinstance(self.encoder, PixelEncoder):
            x_end = self.encoder.prep(end)
            return torch.cat([x_start, x_end - x_start], dim=1)
        if self.representation == "codes":
            return (end - x_start) / self.end_scale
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
    def bound_at(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(H(omega(.|s)), c(s)) for prepared start observations: the two terms of the trained bound at s, nats."""
        z = self.encoder(x)
        omega = self.omega(z)
        return omega.entropy(), self.value(z, omega)
