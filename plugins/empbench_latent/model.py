"""The networks of the latent water-filling estimator (seed: Zhao, Tiomkin & Abbeel 2019, appendix).

enc(S) -> z;  enc_b(a_t..a_{t+k-1}) -> b;  z -> (A(z) in R^{d_z x d_b}, optional offset c(z), optional residual
covariance factor L(z));  dec(z) -> S;  dec_b(b) -> a.  The predicted future latent is A(z_t) b (+ c(z_t)) and the
predicted future observation dec(A(z_t) b (+ c(z_t))).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from empbench.learning.nn import (
    HeadsMLP,
    PCAEncoder,
    PixelEncoder,
    StateFeatures,
    blur_frames,
    gaussian_taps,
    mlp,
    pool_frames,
    principal_directions,
)
from empbench_latent.alphabet import HEAD_BASES, AlphabetHead
from empbench_latent.presets import Preset

__all__ = ["PCAEncoder", "PixelEncoder", "StateFeatures", "mlp", "pool_frames", "LatentModel", "PCAInitEncoder",
           "PCAInitDecoder", "isometry_penalty", "gram_roughness"]


class PCADecoder(nn.Module):
    """The exact inverse of :class:`PCAEncoder` on its subspace: z -> mean + scale * z @ V^T, as an image."""

    def __init__(self, encoder: PCAEncoder, channels: int, size: int) -> None:
        super().__init__()
        self.encoder = [encoder]  # a plain list: the buffers belong to the encoder, not twice to the model
        self.shape = (channels, size // encoder.pool, size // encoder.pool)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        e = self.encoder[0]
        return (e.mean + e.scale * z @ e.components.T).view(-1, *self.shape)


class PCAInitEncoder(nn.Module):
    """A *learned* encoder started at the PCA solution: z = u + g(u), u = W x + w0, where W, w0 are initialised by
    :meth:`fit` to the fixed embedding's projection (:class:`PCAEncoder`'s z) and the residual MLP g starts at zero.
    Every weight is then trained from frames with the seed's loss (plus the decoder's isometry term, which keeps the
    latent metric pinned while the encoder moves). ``scale`` (a buffer) is the PCA codes' scale at the start."""

    def __init__(self, p: Preset, channels: int, size: int) -> None:
        super().__init__()
        self.pool = p.pool
        self.kernel = gaussian_taps(p.blur)
        dim = channels * (size // p.pool) ** 2
        self.proj = nn.Linear(dim, p.d_z)
        self.residual = mlp([p.d_z, *p.residual_hidden, p.d_z])
        nn.init.zeros_(self.residual[-1].weight)
        nn.init.zeros_(self.residual[-1].bias)
        self.register_buffer("scale", torch.tensor(1.0))
        self.register_buffer("fitted", torch.tensor(False))

    def prep(self, frames: torch.Tensor) -> torch.Tensor:
        return blur_frames(pool_frames(frames, self.pool), self.kernel)

    @torch.no_grad()
    def fit(self, x: torch.Tensor, decoder: PCAInitDecoder) -> float:
        """Start encoder and ``decoder`` at the PCA of prepped frames (n, C, H, W): z = V^T (x - mean) / scale and
        x = mean + scale V z. Returns the variance fraction the start keeps."""
        mean, comps, scale, kept = principal_directions(x, self.proj.out_features)
        self.proj.weight.copy_((comps / scale).T)
        self.proj.bias.copy_(-(mean @ comps) / scale)
        decoder.linear.weight.copy_(comps * scale)
        decoder.linear.bias.copy_(mean)
        self.scale.copy_(scale)
        self.fitted.fill_(True)
        return kept

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        u = self.proj(x.flatten(1))
        return u + self.residual(u)


class PCAInitDecoder(nn.Module):
    """The learned decoder paired with :class:`PCAInitEncoder`: x = L z + h(z), L started at the PCA inverse and the
    residual MLP h at zero."""

    def __init__(self, p: Preset, channels: int, size: int) -> None:
        super().__init__()
        self.shape = (channels, size // p.pool, size // p.pool)
        dim = int(np.prod(self.shape))
        self.linear = nn.Linear(p.d_z, dim)
        self.residual = mlp([p.d_z, *p.residual_hidden, dim])
        nn.init.zeros_(self.residual[-1].weight)
        nn.init.zeros_(self.residual[-1].bias)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return (self.linear(z) + self.residual(z)).view(-1, *self.shape)


class PixelDecoder(nn.Module):
    """z -> image (B, C, H/pool, W/pool) in [0, 1] (sigmoid)."""

    def __init__(self, p: Preset, channels: int, size: int) -> None:
        super().__init__()
        s = size // p.pool
        if p.seed_conv:  # the seed's deconv stack: 1024 -> 1x1 -> 5 -> 13 -> 30 -> 64
            self.base = (1024, 1, 1)
            self.fc = nn.Sequential(nn.Linear(p.d_z, 1024), nn.ReLU())
            ws, ks = [128, 64, 32], [5, 5, 6, 6]
            layers: list[nn.Module] = []
            c = 1024
            for w, k in zip(ws, ks):
                layers += [nn.ConvTranspose2d(c, w, k, 2), nn.ReLU()]
                c = w
            layers.append(nn.ConvTranspose2d(c, channels, ks[-1], 2))
            self.deconvs = nn.Sequential(*layers)
            if s != 64:
                raise ValueError("the seed's decoder produces 64x64 images; use pool=1")
        else:
            n = len(p.conv)
            s0 = s // 2 ** n
            self.base = (p.conv[-1], s0, s0)
            self.fc = nn.Sequential(nn.Linear(p.d_z, int(np.prod(self.base))), nn.ReLU())
            layers = []
            widths = list(reversed(p.conv))
            for i in range(n):
                out = widths[i + 1] if i + 1 < n else channels
                layers.append(nn.ConvTranspose2d(widths[i], out, 4, 2, 1))
                if i + 1 < n:
                    layers.append(nn.ReLU())
            self.deconvs = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.deconvs(self.fc(z).view(-1, *self.base)))


ISO_STEP = 0.05  # latent step of the finite-difference Jacobian-vector products of the isometry penalty


def isometry_penalty(base: torch.Tensor, moved: torch.Tensor, c: float) -> torch.Tensor:
    """E_v (||J_dec(z) v||^2 - c)^2 / c^2 from decoded rows ``base`` = dec(z) and ``moved`` = dec(z + h v) (unit v,
    h = :data:`ISO_STEP`, so J v ~ (moved - base) / h). Zero exactly when J^T J = c I along every direction: unit
    latent noise is then the output noise c pulled back, so the decoder fixes the latent metric that the capacity
    is computed in, which nothing else in the seed's loss does (its norm regulariser fixes only the mean norm;
    GUIDE section 4). A random direction per row estimates the deviation of J^T J from c I without forming J."""
    jv2 = ((moved - base) / ISO_STEP).flatten(1).pow(2).sum(1)
    return ((jv2 - c) / c).pow(2).mean()


def gram_roughness(A: torch.Tensor, A_next: torch.Tensor) -> torch.Tensor:
    """E ||A^T A - A'^T A'||_F^2 between the channels A (B, m, n) at z_t and A' at the code one control step
    later: how fast the channel's invariants (its Gram matrix, so its singular values) change along the data.
    Invariant to a rotation of the latent space, which A may legitimately undergo between neighbouring states (in
    the PCA start's coordinates A's columns turn with the pendulum's angle), unlike a penalty on A itself."""
    gram = lambda a: a.transpose(1, 2) @ a  # noqa: E731
    return (gram(A) - gram(A_next)).pow(2).sum((1, 2)).mean()


class LatentModel(nn.Module):
    """All networks of the estimator. ``observation`` is "pixels" (frames (B, H, W, C) uint8) or "state"."""

    def __init__(self, p: Preset, *, observation: str, action_dim: int, action_low: np.ndarray,
                 action_high: np.ndarray, obs_shape: tuple[int, ...] | None = None,
                 state_features: StateFeatures | None = None) -> None:
        super().__init__()
        self.p = p
        self.observation = observation
        self.d_z, self.d_b = p.d_z, p.d_b
        if observation == "pixels":
            h, w, c = obs_shape  # type: ignore[misc]
            if h != w:
                raise ValueError(f"square frames expected, got {obs_shape}")
            if p.encoder == "cnn":
                self.encoder: nn.Module = PixelEncoder(p, c, h)
                self.decoder: nn.Module = PixelDecoder(p, c, h)
            elif p.encoder == "pca":
                self.encoder = PCAEncoder(p, c, h)
                self.decoder = PCADecoder(self.encoder, c, h)
            elif p.encoder == "pca-init":
                self.encoder = PCAInitEncoder(p, c, h)
                self.decoder = PCAInitDecoder(p, c, h)
            else:
                raise ValueError(f"encoder must be 'cnn', 'pca' or 'pca-init'; got {p.encoder!r}")
        else:
            assert state_features is not None
            self.features = state_features
            self.encoder = mlp([state_features.dim, *p.state_hidden, p.d_z])
            self.decoder = mlp([p.d_z, *reversed(p.state_hidden), state_features.dim])
        if p.action_code == "mlp":
            self.act_encoder: nn.Module = mlp([action_dim, *p.act_enc, p.d_b])
            self.act_decoder: nn.Module = mlp([p.d_b, *p.act_dec, action_dim])
        elif p.action_code == "linear":
            self.act_encoder = nn.Linear(action_dim, p.d_b)
            self.act_decoder = mlp([p.d_b, *p.act_dec, action_dim])
        elif p.action_code == "identity":
            if p.d_b != action_dim:
                raise ValueError(f"action_code='identity' needs d_b = k * nu = {action_dim}; got d_b = {p.d_b}")
            self.act_encoder = nn.Identity()
            self.act_decoder = nn.Identity()
        else:
            raise ValueError(f"action_code must be 'mlp', 'linear' or 'identity'; got {p.action_code!r}")
        n_out = p.d_z * p.d_b + (p.d_z if p.offset else 0)
        if p.cov == "diag":
            n_out += p.d_z
        elif p.cov == "full":
            n_out += p.d_z * (p.d_z + 1) // 2
        elif p.cov != "none":
            raise ValueError(f"cov must be 'none', 'diag' or 'full'; got {p.cov!r}")
        if p.a_heads > 1 and p.cov != "none":
            raise ValueError("an ensemble of A-networks (a_heads > 1) learns no residual covariance; use cov='none'")
        sizes = [p.d_z, *p.a_net, n_out]
        self.a_net = (HeadsMLP(p.a_heads, sizes, act=p.a_activation) if p.a_heads > 1
                      else mlp(sizes, act=p.a_activation))
        lo = torch.as_tensor(np.asarray(action_low, dtype=np.float32))
        hi = torch.as_tensor(np.asarray(action_high, dtype=np.float32))
        k = action_dim // len(lo)
        self.register_buffer("act_mid", ((hi + lo) / 2).repeat(k))
        self.register_buffer("act_half", ((hi - lo) / 2).repeat(k))
        # running mean of ||b||^2 over the training data (the "mean_b2" power)
        self.register_buffer("b2_mean", torch.tensor(float(p.d_b)))
        self.register_buffer("steps_done", torch.tensor(0, dtype=torch.int64))
        if p.cov == "full":
            self.register_buffer("tril_idx", torch.tril_indices(p.d_z, p.d_z))
        # built last, so that every other part starts from the same draws as without it
        if p.head_base not in HEAD_BASES:
            raise ValueError(f"head_base must be one of {', '.join(map(repr, HEAD_BASES))}; got {p.head_base!r}")
        self.alphabet_head = (AlphabetHead(p.d_z, action_dim, p.head_hidden, zero_start=p.head_base == "linear")
                              if p.readout == "alphabet" else None)

    # ------------------------------------------------------------------------------------------ parts
    def prep(self, obs: torch.Tensor) -> torch.Tensor:
        """Raw observation batch -> the network input, which is also the reconstruction target."""
        if self.observation == "pixels":
            return self.encoder.prep(obs)
        return self.features(obs)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(z)

    def scale_actions(self, a: torch.Tensor) -> torch.Tensor:
        """Raw action sequences (B, k*nu) -> scaled to [-1, 1] per element."""
        return (a - self.act_mid) / self.act_half

    def encode_actions(self, a: torch.Tensor) -> torch.Tensor:
        return self.act_encoder(self.scale_actions(a))

    def decode_actions(self, b: torch.Tensor) -> torch.Tensor:
        if self.p.action_code == "identity":
            return b * self.act_half + self.act_mid
        return torch.tanh(self.act_decoder(b)) * self.act_half + self.act_mid

    def head_base(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor | None:
        """The alphabet head's base prediction for codes z and scaled action sequences a: the seed's own
        A(z) b + c(z) (``head_base="linear"``), or None (the head's default, z itself)."""
        if self.p.head_base != "linear":
            return None
        A, c, _ = self.transition(z)
        return self.predict(A, self.act_encoder(a), c)

    def alphabet_prediction(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """The alphabet readout's predicted codes for codes z (B, d_z) and scaled action sequences a (B, k*nu)."""
        if self.alphabet_head is None:
            raise ValueError(f"preset {self.p.name!r} has no alphabet head (readout={self.p.readout!r})")
        return self.alphabet_head(z, a, self.head_base(z, a))

    def transition(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """z (B, d_z) -> A (B, d_z, d_b), offset c (B, d_z) or None, covariance factor L (B, d_z, d_z) or None.
        With an ensemble (``a_heads`` > 1), the heads' mean A and mean offset: the ensemble's channel."""
        out = self.a_net(z)
        return self._transition_parts(out.mean(0) if self.p.a_heads > 1 else out)

    def head_transitions(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """:meth:`transition` of every head, stacked head-major along the batch: z (B, d_z) -> A (heads B, d_z, d_b)
        and c (heads B, d_z); what training fits, each head on its own predictions (one head: ``transition``)."""
        if self.p.a_heads == 1:
            return self.transition(z)
        out = self.a_net(z)
        return self._transition_parts(out.reshape(-1, out.shape[-1]))

    def _transition_parts(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        dz, db = self.d_z, self.d_b
        A = out[:, :dz * db].view(-1, dz, db)
        i = dz * db
        c = L = None
        if self.p.offset:
            c = out[:, i:i + dz]
            i += dz
        if self.p.cov == "diag":
            L = torch.diag_embed(torch.exp(0.5 * out[:, i:i + dz].clamp(-12, 8)))
        elif self.p.cov == "full":
            m = dz * (dz + 1) // 2
            v = out[:, i:i + m]
            L = torch.zeros(len(out), dz, dz, dtype=out.dtype, device=out.device)
            L[:, self.tril_idx[0], self.tril_idx[1]] = v
            d = torch.diagonal(L, dim1=-2, dim2=-1)
            L = L - torch.diag_embed(d) + torch.diag_embed(torch.exp(d.clamp(-6, 4)))
        return A, c, L

    @staticmethod
    def predict(A: torch.Tensor, b: torch.Tensor, c: torch.Tensor | None) -> torch.Tensor:
        pred = torch.bmm(A, b.unsqueeze(-1)).squeeze(-1)
        return pred + c if c is not None else pred

    # ------------------------------------------------------------------------------------------- loss
    def _total(self, out: dict[str, torch.Tensor], b: torch.Tensor) -> dict[str, torch.Tensor]:
        """Add the seed's weighted sum of the terms (``loss``) and the batch's power E||b||^2 (``b2``)."""
        p = self.p
        reg = out["reg_b"] + (out["reg_z"] if p.reg_z else 0.0)
        out["loss"] = (p.alpha_obs * out["obs"] + p.alpha_act * out["act"] + p.alpha_lat * out["lat"]
                       + p.alpha_org * out["org"] + p.alpha_reg * reg)
        if "iso" in out:
            out["loss"] = out["loss"] + p.iso_weight * out["iso"]
        if "smooth" in out:
            out["loss"] = out["loss"] + p.gram_smooth_weight * out["smooth"]
        with torch.no_grad():
            out["b2"] = b.pow(2).sum(1).mean()
        return out

    def losses(self, obs_t: torch.Tensor, actions: torch.Tensor, obs_tk: torch.Tensor) -> dict[str, torch.Tensor]:
        """The seed's loss terms (squared L2 norms summed over pixels / components, averaged over the batch)."""
        return self.losses_from_inputs(self.prep(obs_t), actions, self.prep(obs_tk))

    def losses_from_inputs(self, x_t: torch.Tensor, actions: torch.Tensor, x_tk: torch.Tensor
                           ) -> dict[str, torch.Tensor]:
        """:meth:`losses` from the network inputs :meth:`prep` made of the observations (for pixels a fixed
        pooling and blur, which training can compute once for every frame instead of once per batch)."""
        p = self.p
        B = x_t.shape[0]
        z_both = self.encode(torch.cat([x_t, x_tk]))
        z_t, z_tk = z_both[:B], z_both[B:]
        z_s = self.sample_posterior(z_t)  # z_t itself unless the preset's encoder is stochastic
        b = self.encode_actions(actions)
        A, c, L = self.head_transitions(z_s)
        K = p.a_heads  # each head predicts every sample: the rows below are head-major, K B of them
        pred = self.predict(A, self._per_head(b), c)
        target = z_tk.detach() if p.stop_grad_target else z_tk
        iso = p.iso_weight > 0  # one more decoded row per sample, at z_s + ISO_STEP v
        dec = self.decode(torch.cat([z_s, pred, z_s + ISO_STEP * self._iso_directions(z_s)] if iso else [z_s, pred]))
        rec_t, rec_tk = dec[:B], dec[B:(K + 1) * B]
        sq = lambda u: u.pow(2).flatten(1).sum(1).mean()  # noqa: E731
        out = {
            "obs": sq(x_t - rec_t),
            "act": sq(actions - self.decode_actions(b)),
            "org": sq(self._per_head(x_tk) - rec_tk),
            "reg_z": (1 - z_t.pow(2).sum(1) / p.d_z).abs().mean(),
            "reg_b": (1 - b.pow(2).sum(1) / p.d_b).abs().mean(),
        }
        if iso:
            out["iso"] = isometry_penalty(rec_t, dec[(K + 1) * B:], self.iso_target())
        r = self._per_head(target) - pred
        out["lat_sq"] = r.pow(2).sum(1).mean()
        if L is None:
            out["lat"] = out["lat_sq"]
        else:  # Gaussian negative log-likelihood, Sigma = L L^T
            w = torch.linalg.solve_triangular(L, r.unsqueeze(-1), upper=False).squeeze(-1)
            logdet = 2 * torch.log(torch.diagonal(L, dim1=-2, dim2=-1)).sum(1)
            out["lat"] = (0.5 * (w.pow(2).sum(1) + logdet) + 0.5 * p.d_z * math.log(2 * math.pi)).mean()
        return self._total(out, b)

    def _per_head(self, x: torch.Tensor) -> torch.Tensor:
        """A batch repeated once per A-head, head-major (the rows of :meth:`head_transitions`); itself for one head."""
        k = self.p.a_heads
        return x if k == 1 else x.repeat(k, *([1] * (x.dim() - 1)))

    def sample_posterior(self, z: torch.Tensor) -> torch.Tensor:
        """A draw from the fixed-variance posterior N(z, posterior_std^2 I) in training; ``z`` itself in evaluation or
        when ``posterior_std`` is 0 (then no random number is drawn, so deterministic presets keep their streams).

        With the channel's unit latent noise and ``posterior_std = 1`` the encoder's own noise is the channel's: the
        transition is trained on latents as uncertain as the capacity assumes. Measured on the `learned` preset it
        fails (Spearman 0.22): isotropic noise in all d_z dimensions drowns the state (docs/latent.md)."""
        std = self.p.posterior_std
        if not self.training or std <= 0:
            return z
        return z + std * torch.randn_like(z)

    def isometry_loss(self, z: torch.Tensor) -> torch.Tensor:
        """Local-isometry penalty on the decoder at latents ``z`` (B, d_z), see :func:`isometry_penalty`."""
        v = self._iso_directions(z)
        out = self.decode(torch.cat([z, z + ISO_STEP * v]))
        return isometry_penalty(out[:len(z)], out[len(z):], self.iso_target())

    def iso_target(self) -> float:
        """c in J_dec^T J_dec = c I: ``iso_scale``, in units of the PCA start's scale^2 for ``encoder="pca-init"``
        (whose decoder starts as scale * V, an isometry with c = scale^2)."""
        anchor = float(self.encoder.scale) ** 2 if isinstance(self.encoder, PCAInitEncoder) else 1.0
        return float(self.p.iso_scale) * anchor

    @staticmethod
    def _iso_directions(z: torch.Tensor) -> torch.Tensor:
        v = torch.randn_like(z)
        return v / v.norm(dim=1, keepdim=True).clamp_min(1e-12)

    def codes(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 frames (B, H, W, C) -> (B, d_z + 1): z, and the squared reconstruction error ||x - dec(z)||^2 (for
        the fixed PCA embedding the squared norm of the frame's part off its subspace, computed in closed form).
        For training the A-network on a frozen encoder (``encoder="pca"``, or a learned pixel encoder after its
        ``joint_steps``)."""
        if self.observation != "pixels":
            raise ValueError("codes() encodes frames; the state variant trains end to end on states")
        x = self.prep(frames)
        z = self.encoder(x)
        if not isinstance(self.encoder, PCAEncoder):
            err2 = (x - self.decoder(z)).pow(2).flatten(1).sum(1)
            return torch.cat([z, err2.unsqueeze(1)], dim=1)
        # V is orthonormal: ||x - mean||^2 = ||V^T (x - mean)||^2 + perp^2, and V^T (x - mean) = scale * z
        perp2 = (x.flatten(1) - self.encoder.mean).pow(2).sum(1) - (self.encoder.scale * z).pow(2).sum(1)
        return torch.cat([z, perp2.clamp_min(0).unsqueeze(1)], dim=1)

    def losses_from_codes(self, codes_t: torch.Tensor, actions: torch.Tensor, codes_tk: torch.Tensor, *,
                          next_codes: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """:meth:`losses` for the fixed PCA embedding, from precomputed :meth:`codes`; the same values as
        :meth:`losses` on the frames (the exact decoder makes ||S - dec(z')||^2 = perp^2 + scale^2 ||z - z'||^2),
        at a fraction of the cost (no frame is touched during training). For a frozen *learned* encoder trained with
        the isometry term, ``scale^2`` is its target ``iso_scale`` and the predicted-image term is the first-order
        approximation recon^2 + c ||z - z'||^2 (the held-out report decodes the real frames)."""
        p = self.p
        if p.cov != "none":
            raise ValueError("training on frozen codes does not learn a residual covariance; use cov='none'")
        z_t, perp_t = codes_t[:, :-1].float(), codes_t[:, -1].float()
        z_tk, perp_tk = codes_tk[:, :-1].float(), codes_tk[:, -1].float()
        b = self.encode_actions(actions)
        z_s = self.sample_posterior(z_t)
        A, c, _ = self.head_transitions(z_s)
        pred = self.predict(A, self._per_head(b), c)
        s2 = self.encoder.scale.pow(2) if isinstance(self.encoder, PCAEncoder) else torch.tensor(self.iso_target())
        z_tk = self._per_head(z_tk)
        out = {
            "obs": perp_t.mean(),
            "act": (actions - self.decode_actions(b)).pow(2).sum(1).mean(),
            "org": (self._per_head(perp_tk) + s2 * (z_tk - pred).pow(2).sum(1)).mean(),
            "reg_z": (1 - z_t.pow(2).sum(1) / p.d_z).abs().mean(),
            "reg_b": (1 - b.pow(2).sum(1) / p.d_b).abs().mean(),
        }
        # (computed apart from the same square in "org": one shared node would sum the two gradients in another
        # order, and the committed runs' training would no longer repeat to the bit)
        out["lat_sq"] = out["lat"] = (z_tk - pred).pow(2).sum(1).mean()
        if next_codes is not None and p.gram_smooth_weight > 0:
            g = len(next_codes)  # the next codes of the batch's first g samples (the preset's gram_batch)
            A_g = A if g == len(codes_t) else A.view(p.a_heads, len(codes_t), *A.shape[1:])[:, :g].flatten(0, 1)
            out["smooth"] = gram_roughness(A_g, self.head_transitions(next_codes[:, :-1].float())[0])
        return self._total(out, b)

    # --------------------------------------------------------------------------------------- channel
    @torch.no_grad()
    def channel(self, x: torch.Tensor, *, space: str = "latent") -> torch.Tensor:
        """Network input (B, ...) -> the channel matrix (B, m, d_b) to water-fill.

        ``space="latent"``: A(z) (whitened by Sigma(z) when the preset learns one), the seed's channel.
        ``space="output"``: the channel seen in the decoder's output space, J_dec(z0) A(z), linearised at the
        predicted latent of the zero-action sequence z0 = A(z) b(0) (+ c(z)); invariant to the encoder's local
        scale (any local reparametrisation of z is undone by the decoder Jacobian)."""
        z = self.encode(x)
        A, c, L = self.transition(z)
        if space == "output":
            from torch.func import jvp

            b0 = self.encode_actions(self.act_mid.expand(len(z), -1))
            z0 = self.predict(A, b0, c)
            cols = [jvp(self.decoder, (z0,), (A[:, :, j],))[1].flatten(1) for j in range(self.d_b)]
            return torch.stack(cols, dim=-1)
        if L is None:
            return A
        if self.p.whiten_rank is None or self.p.whiten_rank >= self.d_z:
            return torch.linalg.solve_triangular(L, A, upper=False)
        S = L @ L.transpose(-1, -2)
        lam, U = torch.linalg.eigh(S)  # ascending
        r = self.p.whiten_rank
        lam, U = lam[:, -r:], U[:, :, -r:]
        return (U.transpose(-1, -2) @ A) / lam.clamp_min(1e-12).sqrt().unsqueeze(-1)
