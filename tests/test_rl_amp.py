"""AMP: loss and reward values by hand, gradient penalty, history of K frames, reference windows on
real motion capture, and discriminators that learn to separate reference from policy samples."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.env.observation import AMP_DIM
from mjxrestore.rl import amp
from mjxrestore.rl import normalization as nz
from mjxrestore.rl.config import AMPConfig, amp_hparams
from mjxrestore.rl.networks import make_discriminator
from mjxrestore.rl.optim import make_optimizer

HINGES = slice(13, 82)   # amp_features layout: height 1, tilt 6, lin 3, ang 3, hinges 69, rates 69
RATES = slice(82, 151)


@pytest.fixture(scope="module")
def walk_lib(motions_dir):
    from mjxrestore.motion.io import load_clip
    from mjxrestore.motion.library import build_library

    clip = load_clip(motions_dir / "deepmimic" / "humanoid3d_walk.txt", fps=30.0)
    return build_library([clip])


def test_losses_and_rewards_by_hand():
    pos, neg = jnp.array([1.0, 0.0]), jnp.array([-1.0, 1.0])
    # lsgan: 1/2 (mean(0, 1) + mean(0, 4)) = 1.25
    np.testing.assert_allclose(amp.logits_loss(pos, neg, "lsgan"), 1.25, rtol=1e-6)
    # bce at logits 0: 1/2 (log 2 + log 2)
    np.testing.assert_allclose(amp.logits_loss(jnp.zeros(3), jnp.zeros(2), "bce"), np.log(2),
                               rtol=1e-6)
    # negative weights: only the first negative counts -> 1/2 (0.5 + 0) = 0.25
    np.testing.assert_allclose(amp.logits_loss(pos, neg, "lsgan", jnp.array([1.0, 0.0])), 0.25)
    # accuracy: positives > 0: 1 of 2; negatives < 0: 1 of 2 -> 0.5
    np.testing.assert_allclose(amp.disc_accuracy(pos, neg), 0.5)
    # lsgan reward max(0, 1 - (d-1)^2/4): d=1 -> 1, d=0 -> 0.75, d=-1 -> 0, d=3 -> 0
    np.testing.assert_allclose(amp.style_reward(jnp.array([1.0, 0.0, -1.0, 3.0])),
                               [1.0, 0.75, 0.0, 0.0], atol=1e-7)
    # bce reward -log(1 - sigmoid(d)): d=0 -> log 2, d=-20 -> ~2e-9, d=2 -> -log(1-0.8808)
    r = amp.style_reward(jnp.array([0.0, -20.0, 2.0]), "bce")
    np.testing.assert_allclose(r, [np.log(2), np.log1p(np.exp(-20.0)),
                                   -np.log(1 - 1 / (1 + np.exp(-2.0)))], rtol=1e-5)
    with pytest.raises(ValueError, match="loss"):
        amp.style_reward(pos, "wgan")


def test_gradient_penalty_and_weight_l2():
    # A linear discriminator D(x) = w.x + b has ||grad D||^2 = ||w||^2 everywhere.
    params = {"w": jnp.array([0.5, -2.0, 1.0]), "b": jnp.array(3.0)}
    lin = lambda p, x: x @ p["w"] + p["b"]  # noqa: E731
    x = jax.random.normal(jax.random.PRNGKey(0), (7, 3))
    np.testing.assert_allclose(amp.gradient_penalty(lin, params, x), 5.25, rtol=1e-6)
    disc = make_discriminator((4, 3), "relu")
    p = disc.init(jax.random.PRNGKey(1), jnp.zeros((1, 6)))
    k = p["params"]["mlp"]
    logit, total = amp.weight_l2(p)
    np.testing.assert_allclose(logit, np.sum(np.square(k["out"]["kernel"])), rtol=1e-6)
    want = sum(np.sum(np.square(k[n]["kernel"])) for n in ("hidden_0", "hidden_1", "out"))
    np.testing.assert_allclose(total, want, rtol=1e-6)
    # disc_loss adds them with their weights.
    hp = amp_hparams(AMPConfig(w_gp=2.0, w_logit=0.5, w_decay=0.1))
    xp, xn = jnp.ones((4, 6)), -jnp.ones((5, 6))
    loss, m = amp.disc_loss(p, disc.apply, xp, xn, hp, "lsgan")
    np.testing.assert_allclose(loss, m["gan_loss"] + 2.0 * m["grad_penalty"] + 0.5 * logit
                               + 0.1 * total, rtol=1e-6)


def test_history_of_k_frames():
    K, D = 3, 2
    f = lambda v: jnp.full((2, D), float(v))  # noqa: E731  (two envs, constant features)
    h = amp.history_init(f(0), K)
    np.testing.assert_array_equal(h.frames, np.zeros((2, K - 1, D)))
    x, h = amp.history_step(h, f(1), f(1), jnp.array([0, 0]))
    np.testing.assert_array_equal(x[0, :, 0], [0, 0, 1])
    x, h = amp.history_step(h, f(2), f(2), jnp.array([0, 0]))
    np.testing.assert_array_equal(x[1, :, 0], [0, 1, 2])
    # Env 1 ends its episode at the 3rd step: its sample still ends with the final state 3; the
    # next episode starts from state 9 with the reference's past 7, 8 given as reset_past.
    nxt = jnp.array([[3.0, 3.0], [9.0, 9.0]])
    past = jnp.stack([jnp.full((K - 1, D), 0.0), jnp.array([[7.0, 7.0], [8.0, 8.0]])])
    x, h = amp.history_step(h, f(3), nxt, jnp.array([0, 1]), reset_past=past)
    np.testing.assert_array_equal(x[:, :, 0], [[1, 2, 3], [1, 2, 3]])
    np.testing.assert_array_equal(h.frames[:, :, 0], [[2, 3], [7, 8]])
    x, h = amp.history_step(h, nxt, nxt, jnp.array([0, 0]))
    np.testing.assert_array_equal(x[:, :, 0], [[2, 3, 3], [7, 8, 9]])
    # K = 1: samples are single states.
    h1 = amp.history_init(f(5), 1)
    x1, _ = amp.history_step(h1, f(6), f(6), jnp.array([1, 0]))
    assert x1.shape == (2, 1, D) and float(x1[0, 0, 0]) == 6.0
    with pytest.raises(ValueError, match="num_frames"):
        amp.history_init(f(0), 3, past=jnp.zeros((2, 1, D)))


def test_reference_window_spacing_on_real_clip(walk_lib):
    lib, K = walk_lib, 3
    dt = 1.0 / lib.fps
    window = jax.jit(amp.reference_window, static_argnums=(3, 4))
    w = window(lib, jnp.array([0, 0]), jnp.array([10 * dt, 25 * dt]), K, dt)
    assert w.shape == (2, K, AMP_DIM)
    w = np.asarray(w)
    # Oldest first, dt apart: the library's hinge rates are forward differences of its hinge
    # angles, so frame k's rates = (hinges at k+1 - hinges at k) / dt.
    d = np.angle(np.exp(1j * (w[:, 1:, HINGES] - w[:, :-1, HINGES]))) / dt
    np.testing.assert_allclose(d, w[:, :-1, RATES], atol=2e-2)
    # Root height is qpos z of the clip's frames 8, 9, 10 (rows starts[0] + 8.. of the flat arrays).
    rows = int(lib.starts[0]) + np.arange(8, 11)
    np.testing.assert_allclose(w[0, :, 0], np.asarray(lib.qpos[rows, 2]), atol=1e-5)
    s = jax.jit(amp.sample_reference, static_argnums=(2, 3, 4))(lib, jax.random.PRNGKey(0), 64, K,
                                                                 dt)
    assert s.shape == (64, K, AMP_DIM) and bool(jnp.all(jnp.isfinite(s)))


def _train(pools, loss, steps, sizes=(64, 64), lr=1e-3, w_gp=1.0, batch=128):
    """Train a discriminator with optax on minibatches drawn from pools = (train_pos, train_neg,
    test_pos, test_neg), each [P, K, D]; returns held-out accuracy, mean style rewards, losses."""
    tr_pos, tr_neg, te_pos, te_neg = pools
    cfg = AMPConfig(disc_sizes=list(sizes), loss=loss, w_gp=w_gp, learning_rate=lr)
    hp = amp_hparams(cfg)
    disc = make_discriminator(cfg.disc_sizes, cfg.activation)
    opt = make_optimizer(cfg.learning_rate, cfg.max_grad_norm)
    # Per-feature statistics of D shared by the K frames, from both kinds of samples.
    stats = nz.update(nz.update(nz.init(tr_pos.shape[-1]), tr_pos), tr_neg)
    prep = lambda x: amp.disc_input(stats, x, clip=cfg.obs_clip)  # noqa: E731
    params = disc.init(jax.random.PRNGKey(1), prep(tr_pos[:1]))
    opt_state = opt.init(params)
    update = functools.partial(amp.disc_update, apply_fn=disc.apply, optimizer=opt, loss=loss)

    @jax.jit
    def train(params, opt_state, key):
        def body(carry, k):
            p, s = carry
            kp, kn = jax.random.split(k)
            ip = jax.random.randint(kp, (batch,), 0, tr_pos.shape[0])
            ineg = jax.random.randint(kn, (batch,), 0, tr_neg.shape[0])
            p, s, m = update(p, s, prep(tr_pos[ip]), prep(tr_neg[ineg]), hp)
            return (p, s), m["loss"]

        (params, opt_state), losses = jax.lax.scan(body, (params, opt_state),
                                                   jax.random.split(key, steps))
        return params, losses

    params, losses = train(params, opt_state, jax.random.PRNGKey(2))
    lp, ln = disc.apply(params, prep(te_pos)), disc.apply(params, prep(te_neg))
    return (float(amp.disc_accuracy(lp, ln)), float(jnp.mean(amp.style_reward(lp, loss))),
            float(jnp.mean(amp.style_reward(ln, loss))), np.asarray(losses))


@pytest.mark.parametrize("loss", ["lsgan", "bce"])
def test_discriminator_separates_gaussian_transitions(loss):
    # "Transitions" of K = 2 frames of D = 8 features: reference around +0.5, policy around -0.5,
    # unit std: the Bayes accuracy is Phi(2) = 0.977.
    P, K, D = 1024, 2, 8
    ks = jax.random.split(jax.random.PRNGKey(0), 4)
    pools = [(0.5 if i % 2 == 0 else -0.5) + jax.random.normal(k, (P, K, D))
             for i, k in enumerate(ks)]
    acc, r_pos, r_neg, losses = _train(pools, loss, steps=300)
    assert acc > 0.9, acc
    assert r_pos > r_neg + 0.3, (r_pos, r_neg)
    assert losses[-20:].mean() < losses[:20].mean()


def test_discriminator_tells_real_transitions_from_shuffled(walk_lib):
    """Reference pairs (s_t, s_t+dt) of the real walk vs pairs of frames from unrelated times."""
    lib, dt, P = walk_lib, 1.0 / walk_lib.fps, 1024
    ref = jax.jit(amp.sample_reference, static_argnums=(2, 3, 4))
    ks = jax.random.split(jax.random.PRNGKey(0), 6)
    pos = [ref(lib, ks[0], P, 2, dt), ref(lib, ks[1], P, 2, dt)]
    # Negatives: each frame of the pair from its own random time (a pool of single frames).
    singles = ref(lib, ks[2], 4 * P, 1, dt)
    idx = jax.random.randint(ks[3], (2, P, 2), 0, 4 * P)
    neg = [singles[idx[i], 0] for i in range(2)]
    acc, r_pos, r_neg, _ = _train((pos[0], neg[0], pos[1], neg[1]), "lsgan", steps=300,
                                  sizes=(128, 64))
    assert acc > 0.85, (acc, r_pos, r_neg)
    assert r_pos > r_neg + 0.2, (r_pos, r_neg)
