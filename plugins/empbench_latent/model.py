"""The networks of the latent water-filling estimator (seed: Zhao, Tiomkin & Abbeel 2019, appendix).

enc(S) -> z;  enc_b(a_t..a_{t+k-1}) -> b;  z -> (A(z) in R^{d_z x d_b}, optional offset c(z));  dec(z) -> S;
dec_b(b) -> a.  The predicted future latent is A(z_t) b (+ c(z_t)) and the predicted future observation
dec(A(z_t) b (+ c(z_t))).

The encoder is one of (``Preset.trunk``):

* ``"cnn"``: the paper's convolutional encoder and decoder of the frames, trained end to end with the model;
* ``"mlp"``: an MLP encoder and decoder of the codes of a frozen encoder (the state's features, for ``latent-state``),
  trained end to end with the model;
* ``"pca-init"``: the ``learned`` encoder's, a linear projection started at the PCA of the frames plus a residual MLP
  that starts at zero, and the matching decoder (:class:`PCAInitEncoder`);
* ``"none"``: no encoder in the model; it trains on the codes of a frozen encoder
  (:meth:`LatentModel.losses_from_codes`).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from empbench.learning.nn import (
    PixelEncoder,
    blur_frames,
    gaussian_taps,
    mlp,
    pool_frames,
    principal_directions,
)
from empbench_latent.alphabet import AlphabetHead, ControlAffineHead, OneStepHead
from empbench_latent.presets import Preset

TRUNKS = ("cnn", "mlp", "pca-init", "none")
ISO_STEP = 0.05  # latent step of the finite-difference Jacobian-vector products of the isometry penalty


class PCAInitEncoder(nn.Module):
    """A *learned* encoder started at the PCA solution: z = u + g(u), u = W x + w0, where W, w0 are initialised by
    :meth:`fit` to the fixed embedding's projection and the residual MLP g starts at zero. Every weight is then
    trained from frames with the paper's loss (plus the decoder's isometry term, which keeps the latent metric pinned
    while the encoder moves). ``scale`` (a buffer) is the PCA codes' scale at the start."""

    scale: torch.Tensor
    fitted: torch.Tensor

    def __init__(self, p: Preset, channels: int, size: int) -> None:
        super().__init__()
        self.pool = p.pool
        self.kernel = gaussian_taps(p.blur)
        dim = channels * (size // p.pool) ** 2
        self.proj = nn.Linear(dim, p.d_z)
        self.residual = _zero_last(mlp([p.d_z, *p.residual_hidden, p.d_z]))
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
        self.residual = _zero_last(mlp([p.d_z, *p.residual_hidden, dim]))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return (self.linear(z) + self.residual(z)).view(-1, *self.shape)


def _zero_last(net: nn.Sequential) -> nn.Sequential:
    last = net[-1]
    assert isinstance(last, nn.Linear)
    nn.init.zeros_(last.weight)
    nn.init.zeros_(last.bias)
    return net


class PixelDecoder(nn.Module):
    """z -> image (B, C, H/pool, W/pool) in [0, 1] (sigmoid)."""

    def __init__(self, p: Preset, channels: int, size: int) -> None:
        super().__init__()
        s = size // p.pool
        layers: list[nn.Module] = []
        if p.seed_conv:  # the paper's deconv stack: 1024 -> 1x1 -> 5 -> 13 -> 30 -> 64
            if s != 64:
                raise ValueError("the paper's decoder produces 64x64 images; use pool=1")
            self.base: tuple[int, ...] = (1024, 1, 1)
            self.fc = nn.Sequential(nn.Linear(p.d_z, 1024), nn.ReLU())
            c = 1024
            for w, k in zip([128, 64, 32], [5, 5, 6]):
                layers += [nn.ConvTranspose2d(c, w, k, 2), nn.ReLU()]
                c = w
            layers.append(nn.ConvTranspose2d(c, channels, 6, 2))
        else:
            n = len(p.conv)
            self.base = (p.conv[-1], s // 2 ** n, s // 2 ** n)
            self.fc = nn.Sequential(nn.Linear(p.d_z, int(np.prod(self.base))), nn.ReLU())
            widths = list(reversed(p.conv))
            for i in range(n):
                layers.append(nn.ConvTranspose2d(widths[i], widths[i + 1] if i + 1 < n else channels, 4, 2, 1))
                if i + 1 < n:
                    layers.append(nn.ReLU())
        self.deconvs = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.deconvs(self.fc(z).view(-1, *self.base)))


def isometry_penalty(base: torch.Tensor, moved: torch.Tensor, c: float) -> torch.Tensor:
    """E_v (||J_dec(z) v||^2 - c)^2 / c^2 from decoded rows ``base`` = dec(z) and ``moved`` = dec(z + h v) (unit v,
    h = :data:`ISO_STEP`, so J v ~ (moved - base) / h). Zero exactly when J^T J = c I along every direction: unit
    latent noise is then the output noise c pulled back, so the decoder fixes the latent metric that the capacity
    is computed in, which nothing else in the paper's loss does (its norm regulariser fixes only the mean norm;
    see the project guide, section 4). A random direction per row estimates how far J^T J is from c I without J."""
    jv2 = ((moved - base) / ISO_STEP).flatten(1).pow(2).sum(1)
    return ((jv2 - c) / c).pow(2).mean()


def gram_roughness(A: torch.Tensor, A_next: torch.Tensor) -> torch.Tensor:
    """E ||A^T A - A'^T A'||_F^2 between the channels A (B, m, n) at z_t and A' at the code one control step
    later: how fast the channel's invariants (its Gram matrix, so its singular values) change along the data.
    Invariant to a rotation of the latent space, which A may legitimately undergo between neighbouring states, unlike
    a penalty on A itself."""
    def gram(a: torch.Tensor) -> torch.Tensor:
        return a.transpose(1, 2) @ a

    return (gram(A) - gram(A_next)).pow(2).sum((1, 2)).mean()


class LatentModel(nn.Module):
    """All networks of the estimator. ``trunk`` (see module docstring) fixes the encoder; ``input_shape`` is the
    frames' (H, W, C) for the pixel trunks, ``(code_dim,)`` for ``"mlp"`` and ``"none"``."""

    act_mid: torch.Tensor  # buffers (annotated: torch types them as Tensor | Module)
    act_half: torch.Tensor
    b2_mean: torch.Tensor
    steps_done: torch.Tensor

    def __init__(self, p: Preset, *, trunk: str, action_dim: int, action_low: np.ndarray, action_high: np.ndarray,
                 input_shape: tuple[int, ...]) -> None:
        super().__init__()
        if trunk not in TRUNKS:
            raise ValueError(f"trunk must be one of {TRUNKS}; got {trunk!r}")
        self.p, self.trunk = p, trunk
        self.d_z, self.d_b = p.d_z, p.d_b
        self.encoder: nn.Module | None = None
        self.decoder: nn.Module | None = None
        if trunk in ("cnn", "pca-init"):
            h, w, c = input_shape
            if h != w:
                raise ValueError(f"square frames expected, got {input_shape}")
            if trunk == "cnn":
                self.encoder, self.decoder = PixelEncoder(p, c, h), PixelDecoder(p, c, h)
            else:
                self.encoder, self.decoder = PCAInitEncoder(p, c, h), PCAInitDecoder(p, c, h)
        elif trunk == "mlp":
            (dim,) = input_shape
            self.encoder = mlp([dim, *p.state_hidden, p.d_z])
            self.decoder = mlp([p.d_z, *reversed(p.state_hidden), dim])
        if p.action_code == "mlp":
            self.act_encoder: nn.Module = mlp([action_dim, *p.act_enc, p.d_b])
            self.act_decoder: nn.Module = mlp([p.d_b, *p.act_dec, action_dim])
        elif p.action_code == "identity":
            if p.d_b != action_dim:
                raise ValueError(f"action_code='identity' needs d_b = k * nu = {action_dim}; got d_b = {p.d_b}")
            self.act_encoder = nn.Identity()
            self.act_decoder = nn.Identity()
        else:
            raise ValueError(f"action_code must be 'mlp' or 'identity'; got {p.action_code!r}")
        self.a_net = mlp([p.d_z, *p.a_net, p.d_z * p.d_b + (p.d_z if p.offset else 0)])
        lo = torch.as_tensor(np.asarray(action_low, dtype=np.float32))
        hi = torch.as_tensor(np.asarray(action_high, dtype=np.float32))
        k = action_dim // len(lo)
        self.register_buffer("act_mid", ((hi + lo) / 2).repeat(k))
        self.register_buffer("act_half", ((hi - lo) / 2).repeat(k))
        # running mean of ||b||^2 over the training data (the "mean_b2" power)
        self.register_buffer("b2_mean", torch.tensor(float(p.d_b)))
        self.register_buffer("steps_done", torch.tensor(0, dtype=torch.int64))
        # built last, so that every other part starts from the same draws as without it
        self.alphabet_head: AlphabetHead | None = None
        if p.readout == "alphabet":
            steps = {"one-step": OneStepHead, "control-affine": ControlAffineHead}.get(p.head)  # one step composed
            self.alphabet_head = (steps(p.d_z, action_dim, p.head_hidden, nu=len(lo)) if steps is not None
                                  else AlphabetHead(p.d_z, action_dim, p.head_hidden))

    # ------------------------------------------------------------------------------------------ parts
    def prep(self, obs: torch.Tensor) -> torch.Tensor:
        """Raw input batch -> the network input, which is also the reconstruction target (pooled, blurred frames for
        the pixel trunks; the codes themselves otherwise)."""
        if isinstance(self.encoder, PixelEncoder | PCAInitEncoder):
            return self.encoder.prep(obs)
        return obs.float()

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.encoder is None else self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        if self.decoder is None:
            raise ValueError("a model on a frozen encoder's codes has no decoder of its own")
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

    def transition(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """z (B, d_z) -> A (B, d_z, d_b) and the offset c (B, d_z) (None without one)."""
        out = self.a_net(z)
        dz, db = self.d_z, self.d_b
        return out[:, :dz * db].view(-1, dz, db), (out[:, dz * db:dz * db + dz] if self.p.offset else None)

    @staticmethod
    def predict(A: torch.Tensor, b: torch.Tensor, c: torch.Tensor | None) -> torch.Tensor:
        pred = torch.bmm(A, b.unsqueeze(-1)).squeeze(-1)
        return pred + c if c is not None else pred

    # ------------------------------------------------------------------------------------------- loss
    def _total(self, out: dict[str, torch.Tensor], b: torch.Tensor) -> dict[str, torch.Tensor]:
        """Add the paper's weighted sum of the terms (``loss``) and the batch's power E||b||^2 (``b2``)."""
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

    def losses(self, x_t: torch.Tensor, actions: torch.Tensor, x_tk: torch.Tensor) -> dict[str, torch.Tensor]:
        """The paper's loss terms (squared L2 norms summed over pixels / components, averaged over the batch), from
        the network inputs :meth:`prep` makes of the observations."""
        p = self.p
        B = x_t.shape[0]
        z_both = self.encode(torch.cat([x_t, x_tk]))
        z_t, z_tk = z_both[:B], z_both[B:]
        b = self.encode_actions(actions)
        A, c = self.transition(z_t)
        pred = self.predict(A, b, c)
        target = z_tk.detach() if p.stop_grad_target else z_tk
        iso = p.iso_weight > 0  # one more decoded row per sample, at z_t + ISO_STEP v
        dec = self.decode(torch.cat([z_t, pred, z_t + ISO_STEP * self._iso_directions(z_t)] if iso else [z_t, pred]))
        rec_t, rec_tk = dec[:B], dec[B:2 * B]

        def sq(u: torch.Tensor) -> torch.Tensor:
            return u.pow(2).flatten(1).sum(1).mean()

        out = {
            "obs": sq(x_t - rec_t),
            "act": sq(actions - self.decode_actions(b)),
            "org": sq(x_tk - rec_tk),
            "reg_z": (1 - z_t.pow(2).sum(1) / p.d_z).abs().mean(),
            "reg_b": (1 - b.pow(2).sum(1) / p.d_b).abs().mean(),
        }
        if iso:
            out["iso"] = isometry_penalty(rec_t, dec[2 * B:], self.iso_target())
        out["lat"] = (target - pred).pow(2).sum(1).mean()
        return self._total(out, b)

    def iso_target(self) -> float:
        """c in J_dec^T J_dec = c I: ``iso_scale``, in units of the PCA start's scale^2 for the ``"pca-init"`` trunk
        (whose decoder starts as scale * V, an isometry with c = scale^2)."""
        anchor = float(self.encoder.scale) ** 2 if isinstance(self.encoder, PCAInitEncoder) else 1.0
        return float(self.p.iso_scale) * anchor

    @staticmethod
    def _iso_directions(z: torch.Tensor) -> torch.Tensor:
        v = torch.randn_like(z)
        return v / v.norm(dim=1, keepdim=True).clamp_min(1e-12)

    def losses_from_codes(self, z_t: torch.Tensor, actions: torch.Tensor, z_tk: torch.Tensor, *, metric: float,
                          next_codes: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """:meth:`losses` on a frozen encoder's codes: its predicted-image term is ``metric`` ||z - z'||^2, the pixel
        distance a code distance stands for (exact for the fixed PCA embedding, first-order for an encoder trained
        to an isometry), and its reconstruction terms, constants of a frozen encoder, are left out (they move the loss,
        never its gradient). ``next_codes`` (the codes one control step after the batch's first g starts) add the
        Gram-smoothness term."""
        p = self.p
        z_t, z_tk = z_t.float(), z_tk.float()
        b = self.encode_actions(actions)
        A, c = self.transition(z_t)
        pred = self.predict(A, b, c)
        zero = torch.zeros((), device=z_t.device)
        out = {
            "obs": zero,
            "act": (actions - self.decode_actions(b)).pow(2).sum(1).mean(),
            "org": (metric * (z_tk - pred).pow(2).sum(1)).mean(),
            "reg_z": (1 - z_t.pow(2).sum(1) / p.d_z).abs().mean(),
            "reg_b": (1 - b.pow(2).sum(1) / p.d_b).abs().mean(),
        }
        # (computed apart from the same square in "org": one shared node would sum the two gradients in another
        # order, and the committed runs' training would no longer repeat to the bit)
        out["lat"] = (z_tk - pred).pow(2).sum(1).mean()
        if next_codes is not None and p.gram_smooth_weight > 0:
            g = len(next_codes)  # the next codes of the batch's first g samples (the preset's gram_batch)
            out["smooth"] = gram_roughness(A[:g], self.transition(next_codes.float())[0])
        return self._total(out, b)

    # --------------------------------------------------------------------------------------- channel
    @torch.no_grad()
    def channel(self, x: torch.Tensor) -> torch.Tensor:
        """Network input (B, ...) -> the channel matrix A(z) (B, d_z, d_b) to water-fill (the paper's channel)."""
        return self.transition(self.encode(x))[0]

