"""Gaussian diffusion for the in-betweener: schedule arrays, forward noising, the masked loss and
the DDPM / DDIM samplers with known-frame replacement.

Notation (Ho et al. 2020): abar_t = prod_{s<=t} (1 - beta_s); x_t = sqrt(abar_t) x0 + sqrt(1 -
abar_t) eps. The network predicts x0 (default) or eps; either way the sampler works with its x0
estimate, which is overwritten by the known values at known frames (inpainting by replacement),
and the known frames of x_{t-1} are the known values noised to level t-1. At the last step the
noise level is zero, so the returned sample holds the known frames exactly.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.correction import features as F


class Schedule(NamedTuple):
    """Precomputed [N] arrays of an N-step schedule (float32)."""

    betas: jnp.ndarray
    abar: jnp.ndarray  # cumulative product of (1 - beta)
    abar_prev: jnp.ndarray  # abar of step t - 1 (1 at t = 0)
    sqrt_abar: jnp.ndarray
    sqrt_1m_abar: jnp.ndarray
    post_c0: jnp.ndarray  # posterior mean q(x_{t-1} | x_t, x0) = post_c0 x0 + post_ct x_t
    post_ct: jnp.ndarray
    post_var: jnp.ndarray  # posterior variance (beta tilde)


def make_schedule(kind: str, num_steps: int) -> Schedule:
    """Cosine (Nichol & Dhariwal 2021, s = 0.008, betas clipped at 0.999) or linear (Ho et al.,
    1e-4 .. 0.02 scaled to 1000 steps) schedule."""
    n = int(num_steps)
    if kind == "cosine":
        s = 0.008
        f = np.cos((np.arange(n + 1) / n + s) / (1 + s) * math.pi / 2) ** 2
        betas = np.clip(1.0 - f[1:] / f[:-1], 0.0, 0.999)
    elif kind == "linear":
        scale = 1000.0 / n
        betas = np.linspace(scale * 1e-4, scale * 0.02, n)
    else:
        raise ValueError(f"make_schedule: kind must be 'cosine' or 'linear', got {kind!r}")
    abar = np.cumprod(1.0 - betas)
    abar_prev = np.concatenate([[1.0], abar[:-1]])
    post_var = betas * (1.0 - abar_prev) / (1.0 - abar)
    arrs = dict(betas=betas, abar=abar, abar_prev=abar_prev, sqrt_abar=np.sqrt(abar),
                sqrt_1m_abar=np.sqrt(1.0 - abar),
                post_c0=betas * np.sqrt(abar_prev) / (1.0 - abar),
                post_ct=(1.0 - abar_prev) * np.sqrt(1.0 - betas) / (1.0 - abar), post_var=post_var)
    return Schedule(**{k: jnp.asarray(v, jnp.float32) for k, v in arrs.items()})


def _bcast(a, t, ndim):
    return a[t].reshape(t.shape + (1,) * (ndim - t.ndim))


def q_sample(sched: Schedule, x0, t, noise):
    """x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise; x0 [B, ...], t [B] int."""
    return _bcast(sched.sqrt_abar, t, x0.ndim) * x0 + _bcast(sched.sqrt_1m_abar, t, x0.ndim) * noise


def x0_from_output(sched: Schedule, out, x_t, t, prediction: str):
    if prediction == "x0":
        return out
    n = x_t.ndim
    return (x_t - _bcast(sched.sqrt_1m_abar, t, n) * out) / _bcast(sched.sqrt_abar, t, n)


def eps_from_x0(sched: Schedule, x0, x_t, t):
    n = x_t.ndim
    return (x_t - _bcast(sched.sqrt_abar, t, n) * x0) / _bcast(sched.sqrt_1m_abar, t, n)


def _masked_mse(err2, w):
    """Mean of err2 [B, W, C] over channels, weighted over frames by w [B, W]."""
    per_frame = jnp.mean(err2, axis=-1)
    return jnp.sum(per_frame * w) / jnp.maximum(jnp.sum(w), 1e-8)


def _frame_weights(valid, generate, w_target, dtype):
    """valid * (1 + w_target * generate): padding never counts, frames to generate count more."""
    return valid.astype(dtype) * (1.0 + w_target * generate.astype(dtype))


def diffusion_loss(out, target, valid, generate, weights: dict, use_joint_pos: bool):
    """Per-term masked MSE between network output and its target (x0 or eps), both [B, W, D].

    Frames count with weight valid * (1 + w_target * generate) (valid, generate: [B, W]), so
    padding never counts and the frames to generate can count more. Terms: root (pelvis position
    and rotation channels), rot (joint 6D), pos (joint positions, when present).
    Returns (total = sum of w_term * term, dict of every term and the total).
    """
    w = _frame_weights(valid, generate, weights["w_target"], out.dtype)
    err2 = (out - target) ** 2
    terms = {"root": _masked_mse(err2[..., : F.ROOT_ROT.stop], w),
             "rot": _masked_mse(err2[..., F.ROT], w)}
    total = weights["w_root"] * terms["root"] + weights["w_rot"] * terms["rot"]
    if use_joint_pos:
        terms["pos"] = _masked_mse(err2[..., F.POS], w)
        total = total + weights["w_pos"] * terms["pos"]
    terms["total"] = total
    return total, terms


def joint_position_mse(pos_hat, pos, valid, generate, w_target: float):
    """Mean squared joint position error (m^2) between pos_hat and pos [B, W, J, 3], frames
    weighted as in `diffusion_loss`: MPJPE's geometry (an error at the hips moves every joint
    below them), which a loss on rotation channels weighs as if joints were independent."""
    w = _frame_weights(valid, generate, w_target, pos.dtype)
    return _masked_mse(jnp.sum((pos_hat - pos) ** 2, axis=-1), w)


def sampling_steps(sampler: str, num_timesteps: int, ddim_steps: int):
    """(t [S], t_prev [S]) int32: every step for DDPM, `ddim_steps` evenly spaced for DDIM
    (t_prev = -1 marks the final step to x0)."""
    if sampler == "ddpm":
        ts = np.arange(num_timesteps - 1, -1, -1)
    elif sampler == "ddim":
        ts = np.unique(np.round(np.linspace(0, num_timesteps - 1, ddim_steps)).astype(int))[::-1]
    else:
        raise ValueError(f"sampling_steps: sampler must be 'ddpm' or 'ddim', got {sampler!r}")
    prev = np.concatenate([ts[1:], [-1]])
    return jnp.asarray(ts, jnp.int32), jnp.asarray(prev, jnp.int32)


def _normal(rng, derive: Callable, shape, dtype):
    """Standard normal noise of `shape` [B, ...] from the key derive(rng), or with [B] keys from
    each row's own derived key."""
    if rng.shape == ():
        return jax.random.normal(derive(rng), shape, dtype)
    return jax.vmap(lambda k: jax.random.normal(derive(k), shape[1:], dtype))(rng)


def sample(predict_x0: Callable, sched: Schedule, known, c, rng, sampler: str = "ddim",
           ddim_steps: int = 20):
    """Draw x0 [B, W, D] that keeps known frames exactly.

    Args:
      predict_x0: (x_t [B, W, D], t [B] int32) -> x0 estimate [B, W, D] (guidance inside).
      known: [B, W, D] known values (anything where c = 0); c: [B, W] bool known-frame mask.
      rng: one key for the batch, or [B] keys, one per row, so that a row's draw does not
        depend on the rows batched with it (a [1] batch draws what one key does); step i uses
        fold_in(key, i).
    The sampler is a pure step under lax.scan: DDIM (eta = 0) over `ddim_steps` steps, or DDPM
    ancestral sampling over every step with the posterior variance beta tilde.
    """
    N = sched.betas.shape[0]
    ts, prev = sampling_steps(sampler, N, ddim_steps)
    keep = c[..., None]
    B = known.shape[0]
    x = _normal(rng, lambda k: jax.random.fold_in(k, -1 % (2 ** 31)), known.shape, known.dtype)

    def step(x, inp):
        i, t, tp = inp
        k_noise = lambda k: jax.random.split(jax.random.fold_in(k, i))[0]  # noqa: E731
        k_known = lambda k: jax.random.split(jax.random.fold_in(k, i))[1]  # noqa: E731
        tb = jnp.full((B,), t, jnp.int32)
        x0 = jnp.where(keep, known, predict_x0(x, tb))
        ab_prev = jnp.where(tp >= 0, sched.abar[jnp.maximum(tp, 0)], 1.0)
        if sampler == "ddim":
            eps = eps_from_x0(sched, x0, x, tb)
            x_prev = jnp.sqrt(ab_prev) * x0 + jnp.sqrt(1.0 - ab_prev) * eps
        else:
            mean = sched.post_c0[t] * x0 + sched.post_ct[t] * x
            z = _normal(rng, k_noise, x.shape, x.dtype)
            x_prev = mean + jnp.where(t > 0, jnp.sqrt(sched.post_var[t]), 0.0) * z
        noised_known = (jnp.sqrt(ab_prev) * known
                        + jnp.sqrt(1.0 - ab_prev) * _normal(rng, k_known, x.shape, x.dtype))
        return jnp.where(keep, noised_known, x_prev), None

    x, _ = jax.lax.scan(step, x, (jnp.arange(ts.shape[0]), ts, prev))
    return jnp.where(keep, known, x)
