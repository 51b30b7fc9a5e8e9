"""Adversarial motion priors (Peng et al. 2021): discriminator inputs, losses and style reward.

A discriminator sample is K consecutive AMP feature vectors (`env.observation.amp_features`, D = 166
each), [.., K, D]: positives come from the reference motion library, negatives from the policy's
rollouts (the current one and a replay buffer, `rl.replay`). Features are normalised per feature
with running statistics of D (`rl.normalization`, shared by the K frames), clipped, and flattened
to [.., K*D] before the MLP (`networks.make_discriminator`).

Losses (pos = reference, neg = policy; D(x) is the logit):
  lsgan: 1/2 (E_pos[(D - 1)^2] + E_neg[(D + 1)^2])                   (AMP paper, eq. 6)
  bce:   1/2 (E_pos[softplus(-D)] + E_neg[softplus(D)])               (GAIL / ASE)
  + w_gp E_pos[||grad_x D(x)||^2]  + w_logit ||W_logit||^2  + w_decay sum ||W||^2
Style reward of a policy sample:
  lsgan: max(0, 1 - (D - 1)^2 / 4)                                   (AMP paper, eq. 7)
  bce:   -log(1 - sigmoid(D)) = softplus(D)
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax

from mjxrestore.env.observation import amp_features
from mjxrestore.motion.library import MotionLibrary, sample, sample_clip_ids
from mjxrestore.rl import normalization
from mjxrestore.rl.config import DISC_LOSSES, AMPHP


def _check_loss(loss: str):
    if loss not in DISC_LOSSES:
        raise ValueError(f"amp: loss must be one of {DISC_LOSSES}, got {loss!r}")


# ------------------------------------------------------------------ policy samples from rollouts

class AMPHistory(NamedTuple):
    """Per env, the AMP features of the K-1 states before the current one, oldest first."""

    frames: jax.Array  # [N, K-1, D]


def history_init(current, num_frames: int, past=None) -> AMPHistory:
    """History at the start of episodes whose current features are `current` [N, D].

    past [N, K-1, D]: the features of the K-1 preceding states; with reference state
    initialisation use the reference's (`reference_window(lib, clip_id, time, K, dt)[..., :-1, :]`)
    so the first samples of an episode look like motion. None repeats `current` (a standstill).
    """
    if num_frames < 1:
        raise ValueError(f"amp: num_frames must be >= 1, got {num_frames}")
    if past is None:
        past = jnp.broadcast_to(current[..., None, :], current.shape[:-1] + (num_frames - 1,)
                                + current.shape[-1:])
    if past.shape[-2] != num_frames - 1:
        raise ValueError(f"amp.history_init: past must hold num_frames - 1 = {num_frames - 1} "
                         f"frames, got shape {past.shape}")
    return AMPHistory(frames=jnp.asarray(past, jnp.float32))


def history_step(hist: AMPHistory, final_feat, next_feat, done, reset_past=None):
    """One env step: the discriminator sample it produced and the history for the next step.

    Args:
      final_feat: [N, D] features of the state the step reached (before any auto-reset).
      next_feat: [N, D] features of the state the next step starts from (after auto-reset; equal to
        final_feat where not done).
      done: [N] the step ended the episode.
      reset_past: [N, K-1, D] history for envs that reset (see `history_init`); None repeats
        next_feat.
    Returns:
      (sample [N, K, D], new AMPHistory).
    """
    x = jnp.concatenate([hist.frames, final_feat[..., None, :].astype(jnp.float32)], axis=-2)
    cont = x[..., 1:, :]
    if reset_past is None:
        reset_past = jnp.broadcast_to(next_feat[..., None, :], cont.shape)
    done = jnp.asarray(done).astype(bool)[..., None, None]
    return x, AMPHistory(frames=jnp.where(done, reset_past.astype(jnp.float32), cont))


# ------------------------------------------------------------------ reference samples

def reference_window(lib: MotionLibrary, clip_ids, end_times, num_frames: int, dt: float):
    """AMP features of clips `clip_ids` at end_times - (K-1-k) dt, k = 0..K-1: [.., K, D].

    Times before a clip's start clamp to its first frame (the library clamps).
    """
    offs = (jnp.arange(num_frames, dtype=jnp.float32) - (num_frames - 1)) * jnp.float32(dt)
    times = jnp.asarray(end_times, jnp.float32)[..., None] + offs
    ids = jnp.broadcast_to(jnp.asarray(clip_ids, jnp.int32)[..., None], times.shape)
    f = sample(lib, ids, times)
    return amp_features(f.qpos, f.qvel).astype(jnp.float32)


def sample_reference(lib: MotionLibrary, rng, batch_size: int, num_frames: int, dt: float):
    """`batch_size` reference samples [B, K, D]: clips by the library's weights, end times uniform
    over each clip's span, leaving the first (K-1) dt out where the clip is long enough."""
    r_id, r_t = jax.random.split(rng)
    ids = sample_clip_ids(lib, r_id, (int(batch_size),))
    dur = lib.durations()[ids]
    lo = jnp.minimum((num_frames - 1) * jnp.float32(dt), dur)
    t = lo + jax.random.uniform(r_t, (int(batch_size),)) * (dur - lo)
    return reference_window(lib, ids, t, num_frames, dt)


# ------------------------------------------------------------------ discriminator

def disc_input(stats: normalization.RunningStats | None, x, clip=None, eps: float = 1e-5):
    """Normalise samples x [.., K, D] per feature with stats of shape [D] (None: no
    normalisation), clip, and flatten to [.., K*D]."""
    if stats is not None:
        x = normalization.normalize(stats, x, clip=clip, eps=eps)
    return x.reshape(x.shape[:-2] + (x.shape[-2] * x.shape[-1],))


def _wmean(x, w):
    if w is None:
        return jnp.mean(x)
    return jnp.sum(w * x) / jnp.maximum(jnp.sum(w), 1.0)


def logits_loss(pos_logits, neg_logits, loss: str = "lsgan", neg_weight=None):
    """The GAN term of the discriminator loss from logits [Bp], [Bn] (neg_weight [Bn] optional)."""
    _check_loss(loss)
    if loss == "lsgan":
        lp, ln = jnp.square(pos_logits - 1.0), jnp.square(neg_logits + 1.0)
    else:
        lp, ln = jax.nn.softplus(-pos_logits), jax.nn.softplus(neg_logits)
    return 0.5 * (jnp.mean(lp) + _wmean(ln, neg_weight))


def disc_accuracy(pos_logits, neg_logits, neg_weight=None):
    """Share of samples on the right side of 0, averaged over positives and negatives."""
    return 0.5 * (jnp.mean((pos_logits > 0).astype(jnp.float32))
                  + _wmean((neg_logits < 0).astype(jnp.float32), neg_weight))


def gradient_penalty(apply_fn: Callable, params, x_pos):
    """E[||grad_x D(x)||^2] over positives x_pos [B, I] (samples are independent, so the gradient
    of the batch sum gives every sample's own gradient)."""
    g = jax.grad(lambda x: jnp.sum(apply_fn(params, x)))(x_pos)
    return jnp.mean(jnp.sum(jnp.square(g), axis=-1))


def _kernels(params):
    leaves = jax.tree_util.tree_flatten_with_path(params)[0]
    out = []
    for path, leaf in leaves:
        names = [getattr(k, "key", getattr(k, "name", None)) for k in path]
        if names and names[-1] == "kernel":
            out.append((names, leaf))
    return out


def weight_l2(params):
    """(||W_logit||^2 of kernels under a module named "out", sum of ||W||^2 of every kernel)."""
    ks = _kernels(params)
    logit = sum((jnp.sum(jnp.square(w)) for n, w in ks if "out" in n), jnp.zeros(()))
    total = sum((jnp.sum(jnp.square(w)) for _, w in ks), jnp.zeros(()))
    return logit, total


def disc_loss(params, apply_fn: Callable, x_pos, x_neg, hp: AMPHP, loss: str = "lsgan",
              neg_weight=None):
    """Total discriminator loss on prepared inputs x_pos [Bp, I], x_neg [Bn, I] (`disc_input`).

    Returns (loss [], metrics dict: gan_loss, grad_penalty, logit_l2, weight_l2, accuracy,
    pos_logit, neg_logit).
    """
    pos = apply_fn(params, x_pos)
    neg = apply_fn(params, x_neg)
    gan = logits_loss(pos, neg, loss, neg_weight)
    gp = gradient_penalty(apply_fn, params, x_pos)
    logit_l2, all_l2 = weight_l2(params)
    total = gan + hp.w_gp * gp + hp.w_logit * logit_l2 + hp.w_decay * all_l2
    sg = jax.lax.stop_gradient
    metrics = {"gan_loss": sg(gan), "grad_penalty": sg(gp), "logit_l2": sg(logit_l2),
               "weight_l2": sg(all_l2), "accuracy": sg(disc_accuracy(pos, neg, neg_weight)),
               "pos_logit": sg(jnp.mean(pos)), "neg_logit": sg(_wmean(neg, neg_weight))}
    return total, metrics


def disc_update(params, opt_state, x_pos, x_neg, hp: AMPHP, *, apply_fn: Callable, optimizer,
                loss: str = "lsgan", neg_weight=None):
    """One optimiser step on `disc_loss`. apply_fn, optimizer and loss are static (partial them
    before jit). Returns (params, opt_state, metrics)."""
    (total, metrics), grads = jax.value_and_grad(disc_loss, has_aux=True)(
        params, apply_fn, x_pos, x_neg, hp, loss, neg_weight)
    updates, opt_state = optimizer.update(grads, opt_state, params)
    params = optax.apply_updates(params, updates)
    return params, opt_state, {**metrics, "loss": total}


def style_reward(logits, loss: str = "lsgan"):
    """Per-sample style reward from discriminator logits [..] (stop-gradient)."""
    _check_loss(loss)
    d = jax.lax.stop_gradient(logits)
    if loss == "lsgan":
        return jnp.maximum(0.0, 1.0 - 0.25 * jnp.square(d - 1.0))
    return jax.nn.softplus(d)
