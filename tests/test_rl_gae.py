"""GAE with separate termination (no bootstrap) and truncation (bootstrap from V(final_obs))."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.rl.gae import gae


def _case():
    # T = 3 steps, N = 2 envs, gamma = 0.5, lambda = 0.5 (gamma * lambda = 0.25).
    # env 0: rewards 1, 2, 3; values 0.5, 1.0, 1.5; terminated at t = 1; bootstrap V(obs_3) = 2.
    #   t=2: delta = 3 + 0.5*2 - 1.5 = 2.5                         A = 2.5
    #   t=1: terminated: delta = 2 + 0 - 1.0 = 1.0                  A = 1.0 (no carry past the end)
    #   t=0: delta = 1 + 0.5*V_1(=1.0) - 0.5 = 1.0                  A = 1.0 + 0.25*1.0 = 1.25
    #   targets = A + V = 1.75, 2.0, 4.0
    # env 1: rewards 0, 1, 1; values 2, 4, 0; truncated at t = 0 with V(final_obs_0) = 6;
    #   bootstrap 8. final_values elsewhere are sentinels 100 that must not be read.
    #   t=2: delta = 1 + 0.5*8 - 0 = 5                              A = 5
    #   t=1: delta = 1 + 0.5*V_2(=0) - 4 = -3                       A = -3 + 0.25*5 = -1.75
    #   t=0: truncated: delta = 0 + 0.5*6 - 2 = 1                   A = 1 (no carry)
    #   targets = 3, 2.25, 5
    rewards = np.array([[1, 0], [2, 1], [3, 1]], np.float32)
    values = np.array([[0.5, 2], [1.0, 4], [1.5, 0]], np.float32)
    final_values = np.array([[100, 6], [100, 100], [100, 100]], np.float32)
    terminated = np.array([[0, 0], [1, 0], [0, 0]], np.float32)
    truncated = np.array([[0, 1], [0, 0], [0, 0]], np.float32)
    bootstrap = np.array([2.0, 8.0], np.float32)
    return rewards, values, final_values, bootstrap, terminated, truncated


def test_hand_computed():
    adv, tgt = gae(*_case(), gamma=0.5, gae_lambda=0.5)
    np.testing.assert_allclose(adv, [[1.25, 1.0], [1.0, -1.75], [2.5, 5.0]], atol=1e-6)
    np.testing.assert_allclose(tgt, [[1.75, 3.0], [2.0, 2.25], [4.0, 5.0]], atol=1e-6)


def test_terminated_wins_over_truncated():
    r, v, fv, b, term, trunc = _case()
    trunc2 = trunc.copy()
    trunc2[1, 0] = 1.0  # env 0 at t=1 is both: no bootstrap from its sentinel 100
    adv, _ = gae(r, v, fv, b, term, trunc2, 0.5, 0.5)
    np.testing.assert_allclose(adv[:, 0], [1.25, 1.0, 2.5], atol=1e-6)


def _reference(r, v, fv, b, term, trunc, gamma, lam):
    T, N = r.shape
    adv = np.zeros((T, N))
    for n in range(N):
        a = 0.0
        for t in reversed(range(T)):
            if term[t, n]:
                nxt, a = 0.0, 0.0
            elif trunc[t, n]:
                nxt, a = fv[t, n], 0.0
            else:
                nxt = v[t + 1, n] if t + 1 < T else b[n]
            delta = r[t, n] + gamma * nxt - v[t, n]
            a = delta + gamma * lam * a
            adv[t, n] = a
    return adv


def test_matches_loop_on_random_rollout():
    rng = np.random.default_rng(0)
    T, N = 17, 5
    r, v, fv = (rng.normal(size=(T, N)).astype(np.float32) for _ in range(3))
    b = rng.normal(size=N).astype(np.float32)
    term = (rng.random((T, N)) < 0.1).astype(np.float32)
    trunc = ((rng.random((T, N)) < 0.1) & (term == 0)).astype(np.float32)
    adv, tgt = jax.jit(gae)(r, v, fv, b, term, trunc, 0.97, 0.9)
    want = _reference(r, v, fv, b, term, trunc, 0.97, 0.9)
    np.testing.assert_allclose(adv, want, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(tgt, want + v, rtol=1e-5, atol=1e-5)


def test_lambda_limits():
    rng = np.random.default_rng(1)
    T, N = 6, 3
    r, v = rng.normal(size=(T, N)), rng.normal(size=(T, N))
    b = rng.normal(size=N)
    z = np.zeros((T, N))
    g = 0.9
    # lambda = 1, no episode ends: targets are the discounted returns bootstrapped at the end.
    _, tgt = gae(r, v, z, b, z, z, g, 1.0)
    ret = np.zeros((T, N))
    acc = b.copy()
    for t in reversed(range(T)):
        acc = r[t] + g * acc
        ret[t] = acc
    np.testing.assert_allclose(tgt, ret, rtol=1e-5, atol=1e-5)
    # lambda = 0: one-step TD errors.
    adv0, _ = gae(r, v, z, b, z, z, g, 0.0)
    nxt = np.concatenate([v[1:], b[None]], 0)
    np.testing.assert_allclose(adv0, r + g * nxt - v, rtol=1e-5, atol=1e-5)


def test_vmapped_over_gamma_and_bad_shapes():
    case = _case()
    f = jax.vmap(lambda g: gae(*case, gamma=g, gae_lambda=0.5)[0])
    out = f(jnp.array([0.5, 0.0]))
    np.testing.assert_allclose(out[0], [[1.25, 1.0], [1.0, -1.75], [2.5, 5.0]], atol=1e-6)
    # gamma = 0: advantages are r - V.
    np.testing.assert_allclose(out[1], case[0] - case[1], atol=1e-6)
    with pytest.raises(ValueError, match="bootstrap_value"):
        gae(*case[:3], np.zeros(3), *case[4:], 0.9, 0.9)
    with pytest.raises(ValueError, match="share"):
        gae(case[0], case[1][:2], *case[2:], 0.9, 0.9)
