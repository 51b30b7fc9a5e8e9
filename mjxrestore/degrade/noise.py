"""Temporally correlated Gaussian noise: white noise smoothed by a unit-energy Gaussian kernel.

Because the kernel has unit L2 norm, every sample keeps a standard deviation of exactly 1 while
neighbouring frames are correlated with rho(k) = sum_i w_i w_{i+k} (about exp(-k^2 / 4 sigma^2)).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np


def gaussian_kernel(sigma_frames: float) -> np.ndarray:
    """Gaussian taps [2h+1] (h = ceil(3 sigma)) with unit L2 norm; [1.] for sigma = 0."""
    if sigma_frames <= 0:
        return np.ones(1)
    h = max(1, math.ceil(3.0 * sigma_frames))
    x = np.arange(-h, h + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma_frames) ** 2)
    return k / np.linalg.norm(k)


def autocorrelation(kernel: np.ndarray, lag: int) -> float:
    """Correlation between samples `lag` frames apart of noise made with this kernel."""
    k = np.asarray(kernel, dtype=np.float64)
    if lag >= len(k):
        return 0.0
    return float(np.sum(k[: len(k) - lag] * k[lag:]))


def correlated_noise(rng, num_frames: int, shape: tuple[int, ...], sigma_frames: float,
                     dtype=jnp.float32):
    """Unit-variance noise [num_frames, *shape] correlated over ~sigma_frames frames.

    The white noise is drawn 2h frames longer than needed and convolved without padding, so the
    first and last frames are as noisy as the middle ones.
    """
    k = gaussian_kernel(sigma_frames)
    n = len(k)
    white = jax.random.normal(rng, (num_frames + n - 1, int(np.prod(shape, dtype=np.int64))),
                              dtype)
    if n == 1:
        return white.reshape((num_frames,) + tuple(shape))
    lhs = white.T[:, None, :]  # [D, 1, L]: batch, channel, time
    rhs = jnp.asarray(k[::-1].copy(), dtype)[None, None, :]  # [out, in, taps]
    out = jax.lax.conv_general_dilated(lhs, rhs, window_strides=(1,), padding="VALID")
    return out[:, 0, :].T.reshape((num_frames,) + tuple(shape))


def smooth(x, sigma_frames: float):
    """Gaussian smoothing of x [T, ...] along time with edge padding (weights sum to 1)."""
    if sigma_frames <= 0:
        return jnp.asarray(x)
    k = gaussian_kernel(sigma_frames)
    k = k / k.sum()
    h = (len(k) - 1) // 2
    x = jnp.asarray(x)
    flat = x.reshape(x.shape[0], -1)
    padded = jnp.concatenate([jnp.repeat(flat[:1], h, 0), flat, jnp.repeat(flat[-1:], h, 0)], 0)
    out = jax.lax.conv_general_dilated(padded.T[:, None, :], jnp.asarray(k, x.dtype)[None, None],
                                       window_strides=(1,), padding="VALID")
    return out[:, 0, :].T.reshape(x.shape)
