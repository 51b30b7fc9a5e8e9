"""The in-betweener's networks (Flax linen): a ViT mask encoder and a 1D temporal UNet denoiser.

GMD / CondMDI style input: the noisy sample x_t [B, W, D], the keyframe signal c [B, W, 1] (1 where
a frame is known) and the known frames (zeros where unknown) are concatenated as channels. The
timestep (sinusoidal embedding + MLP) and the per-frame video condition modulate every residual
block by FiLM (scale and shift). The video condition is the sum of a mask feature (ViT over the
cropped human mask, plus the camera's viewing direction in the canonical frame) and a keypoint
feature (MLP over the normalised COCO-17 detections, `keypoints2d`, plus the viewing direction).
Frames without a mask or without keypoints, and samples whose condition is dropped (classifier-free
guidance, the ablations), use a learned null feature for that signal. With `video_channels` the
two per-frame features also enter the UNet as input channels beside x_t, so that the first
convolution sees the video at each frame directly (FiLM through a summed embedding is a weaker
path, and small models learnt to ignore it: BENCHMARKS.md).
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax.numpy as jnp

from mjxrestore.correction.config import InbetweenConfig
from mjxrestore.correction.features import feature_dim


def sinusoidal_embedding(t, dim: int):
    """[B, dim] sin/cos features of integer timesteps t [B] (Transformer frequencies)."""
    half = dim // 2
    freqs = jnp.exp(-math.log(10000.0) * jnp.arange(half, dtype=jnp.float32) / max(half - 1, 1))
    arg = jnp.asarray(t, jnp.float32)[:, None] * freqs[None]
    return jnp.concatenate([jnp.sin(arg), jnp.cos(arg)], axis=-1)


class TimeEmbedding(nn.Module):
    dim: int

    @nn.compact
    def __call__(self, t):
        h = sinusoidal_embedding(t, self.dim)
        h = nn.silu(nn.Dense(4 * self.dim)(h))
        return nn.Dense(self.dim)(h)


class ViTBlock(nn.Module):
    dim: int
    heads: int

    @nn.compact
    def __call__(self, x):
        h = nn.LayerNorm()(x)
        x = x + nn.MultiHeadDotProductAttention(num_heads=self.heads)(h, h)
        h = nn.LayerNorm()(x)
        h = nn.Dense(self.dim)(nn.gelu(nn.Dense(4 * self.dim)(h)))
        return x + h


class MaskEncoder(nn.Module):
    """ViT over cropped masks [N, S, S] in [0, 1] -> features [N, out_dim] (mean-pooled tokens)."""

    patch: int
    dim: int
    depth: int
    heads: int
    out_dim: int

    @nn.compact
    def __call__(self, masks):
        x = nn.Conv(self.dim, (self.patch, self.patch), strides=(self.patch, self.patch),
                    padding="VALID", name="patchify")(masks[..., None] * 2.0 - 1.0)
        N = x.shape[0]
        x = x.reshape(N, -1, self.dim)
        pos = self.param("pos_embed", nn.initializers.normal(0.02), x.shape[1:])
        x = x + pos
        for i in range(self.depth):
            x = ViTBlock(self.dim, self.heads, name=f"block{i}")(x)
        x = nn.LayerNorm()(x).mean(axis=1)
        return nn.Dense(self.out_dim)(x)


class KeypointEncoder(nn.Module):
    """MLP over normalised keypoint features [..., 51] -> [..., out_dim]."""

    hidden: int
    out_dim: int

    @nn.compact
    def __call__(self, feats):
        h = nn.silu(nn.Dense(self.hidden)(feats))
        h = nn.silu(nn.Dense(self.hidden)(h))
        return nn.Dense(self.out_dim)(h)


class ResBlock(nn.Module):
    """GroupNorm-SiLU-Conv twice; the per-frame condition [B, W, E] gives FiLM scale and shift."""

    channels: int
    groups: int

    @nn.compact
    def __call__(self, x, cond):
        h = nn.Conv(self.channels, (3,))(nn.silu(nn.GroupNorm(self.groups)(x)))
        scale, shift = jnp.split(nn.Dense(2 * self.channels)(nn.silu(cond)), 2, axis=-1)
        h = nn.GroupNorm(self.groups)(h) * (1.0 + scale) + shift
        h = nn.Conv(self.channels, (3,), kernel_init=nn.initializers.zeros)(nn.silu(h))
        skip = x if x.shape[-1] == self.channels else nn.Dense(self.channels)(x)
        return skip + h


def _pool(cond):
    """Average pairs of frames: [B, W, E] -> [B, W / 2, E]."""
    B, W, E = cond.shape
    return cond.reshape(B, W // 2, 2, E).mean(axis=2)


class UNet1D(nn.Module):
    """Temporal UNet: x [B, W, C_in], cond [B, W, E] -> [B, W, out_dim]."""

    base: int
    mults: tuple
    groups: int
    out_dim: int
    res_blocks: int = 2

    @nn.compact
    def __call__(self, x, cond):
        h = nn.Conv(self.base, (3,), name="stem")(x)
        skips, conds = [], [cond]
        for i, m in enumerate(self.mults):
            for _ in range(self.res_blocks):
                h = ResBlock(self.base * m, self.groups)(h, conds[-1])
            skips.append(h)
            if i < len(self.mults) - 1:
                h = nn.Conv(self.base * m, (3,), strides=(2,))(h)
                conds.append(_pool(conds[-1]))
        c_mid = conds[-1]
        h = ResBlock(self.base * self.mults[-1], self.groups)(h, c_mid)
        h = ResBlock(self.base * self.mults[-1], self.groups)(h, c_mid)
        for i in reversed(range(len(self.mults))):
            if i < len(self.mults) - 1:
                h = jnp.repeat(h, 2, axis=1)
                h = nn.Conv(self.base * self.mults[i], (3,))(h)
            h = jnp.concatenate([h, skips[i]], axis=-1)
            for _ in range(self.res_blocks):
                h = ResBlock(self.base * self.mults[i], self.groups)(h, conds[i])
        h = nn.silu(nn.GroupNorm(self.groups)(h))
        return nn.Conv(self.out_dim, (3,), kernel_init=nn.initializers.zeros, name="head")(h)


class Denoiser(nn.Module):
    """The in-betweener network. `encode` turns the video signals into per-frame conditions once
    per window; `denoise` is called at every diffusion step; `__call__` does both (used by init)."""

    cfg: InbetweenConfig

    def setup(self):
        c = self.cfg
        self.dim = feature_dim(c.use_joint_pos)
        self.time = TimeEmbedding(c.time_dim)
        if c.use_masks:
            self.mask_encoder = MaskEncoder(c.patch, c.vit_dim, c.vit_depth, c.vit_heads,
                                            c.mask_dim)
            self.view_proj = nn.Dense(c.mask_dim)
            self.null_mask = self.param("null_mask", nn.initializers.normal(0.02), (c.mask_dim,))
            self.mask_proj = nn.Dense(c.time_dim)
        if c.use_keypoints:
            self.kp_encoder = KeypointEncoder(c.kp_hidden, c.kp_dim)
            self.kp_view_proj = nn.Dense(c.kp_dim)
            self.null_kp = self.param("null_kp", nn.initializers.normal(0.02), (c.kp_dim,))
            self.kp_proj = nn.Dense(c.time_dim)
        self.unet = UNet1D(c.base_channels, tuple(c.channel_mults), c.groups, self.dim,
                           c.res_blocks)

    def encode(self, masks, view, mask_valid, kp, kp_valid):
        """Per-frame video conditions [B, W, time_dim (+ mask_dim + kp_dim with
        `video_channels`: the features themselves, for `denoise`'s input channels)] from crops
        masks [B, W, S, S], viewing directions view [B, W, 3], mask_valid [B, W], keypoint
        features kp [B, W, 51] (`keypoints2d.keypoint_features`) and kp_valid [B, W] (False: the
        signal's null feature). Callers treat it as one opaque array."""
        B, W = masks.shape[:2]
        cond = jnp.zeros((B, W, self.cfg.time_dim), jnp.float32)
        channels = []
        if self.cfg.use_masks:
            f = self.mask_encoder(masks.reshape((B * W,) + masks.shape[2:])).reshape(B, W, -1)
            f = jnp.where(mask_valid[..., None], f + self.view_proj(view), self.null_mask)
            cond = cond + self.mask_proj(f)
            channels.append(f)
        if self.cfg.use_keypoints:
            f = jnp.where(kp_valid[..., None], self.kp_encoder(kp) + self.kp_view_proj(view),
                          self.null_kp)
            cond = cond + self.kp_proj(f)
            channels.append(f)
        if self.cfg.video_channels:
            cond = jnp.concatenate([cond] + channels, axis=-1)
        return cond

    def denoise(self, x_t, c, known, t, video_cond):
        """Network output [B, W, D] (x0 or eps by `cfg.prediction`) for x_t [B, W, D], c [B, W],
        known [B, W, D] (zeros where c = 0), t [B] int and video_cond [B, W, time_dim]
        (`encode`)."""
        E = self.cfg.time_dim
        cond = self.time(t)[:, None, :] + video_cond[..., :E]
        x = jnp.concatenate([x_t, c[..., None].astype(x_t.dtype), known, video_cond[..., E:]],
                            axis=-1)
        return self.unet(x, cond)

    def __call__(self, x_t, c, known, t, masks, view, mask_valid, kp, kp_valid):
        return self.denoise(x_t, c, known, t, self.encode(masks, view, mask_valid, kp, kp_valid))
