"""PPO+AMP training as one jitted iteration over vmapped MJX envs, data-parallel over devices.

One iteration = rollout of `unroll_length` control steps over all envs (lax.scan), AMP style reward
from the discriminator, GAE, PPO epochs over shuffled minibatches, discriminator epochs (reference
positives vs current and replayed policy negatives), normaliser updates. `Trainer.iteration` is a
pure function of `TrainState`; `Trainer.compile` jits it with explicit shardings and buffer
donation; the host loop (`mjxrestore.rl.run`) only logs and checkpoints.

Sharding: one mesh with the single axis `AXIS` over the devices; every array with a leading env
axis (the env state, AMP history) is split along it, everything else is replicated. Means over the
env batch (losses, statistics) are global means, so XLA all-reduces gradients exactly where the loss
averages the batch: that is the one place where gradients are averaged, and 1-device and N-device
runs of one seed compute the same numbers up to float rounding.

Several trainings in one program (`iteration_many`): the iteration vmapped over a leading member
axis of stacked `TrainState`s, with the numeric hyperparameters (`MemberHP`: PPO, AMP and env) as
traced, stacked arguments instead of constants, so seeds and numeric sweeps share one compile. One
device for now.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from mjxrestore.env import imitation as E
from mjxrestore.env.observation import AMP_DIM
from mjxrestore.rl import amp as A
from mjxrestore.rl import normalization as N
from mjxrestore.rl import replay as RB
from mjxrestore.rl.config import AMPHP, PPOHP, AMPConfig, PPOConfig, amp_hparams, ppo_hparams
from mjxrestore.rl.gae import gae
from mjxrestore.rl.networks import (PPOParams, log_prob, make_discriminator,
                                    ppo_networks_from_config)
from mjxrestore.rl.optim import get_learning_rate, make_optimizer, set_learning_rate
from mjxrestore.rl.ppo_loss import PPOBatch, gaussian_kl, kl_adaptive_lr, ppo_loss

AXIS = "data"
# Step fractions the trust region's line search tries (`ppo.kl_stop`): 1, 1/2, ..., 1/4096.
BACKTRACK = (2.0 ** -np.arange(13)).astype(np.float32)


def _l2_norm(tree) -> jax.Array:
    """Euclidean norm of every leaf together (optax.global_norm, deprecated in optax 0.2.9)."""
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree_util.tree_leaves(tree)))


class TrainState(NamedTuple):
    params: PPOParams
    opt_state: Any
    disc_params: Any
    disc_opt_state: Any
    obs_stats: N.RunningStats
    amp_stats: N.RunningStats
    replay: RB.ReplayState
    env_state: E.EnvState       # [num_envs, ...]
    amp_hist: A.AMPHistory      # [num_envs, K-1, D]
    rng: jax.Array
    iteration: jax.Array        # [] int32


def with_shared_buffers(state: TrainState, env_params: E.EnvParams) -> TrainState:
    """`state` with the env's MuJoCo Warp buffers shared by all worlds taken from
    `env_params.data0` (`E.shared_from`): what a function vmapped over training states (members
    of a sweep, clips in adapt) must return, or the buffers escape its vmap. No-op on MJX-JAX."""
    es = state.env_state
    return state._replace(env_state=es.replace(data=E.shared_from(env_params.data0, es.data)))


class MemberHP(NamedTuple):
    """Traced hyperparameters of the members of a vmapped program, each leaf [B]."""

    ppo: PPOHP
    amp: AMPHP
    env: E.EnvHP


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    final_obs: jax.Array
    amp_sample: jax.Array       # [N, K, D]
    metrics: dict


def make_mesh(num_devices: int = 0) -> Mesh:
    """A 1-D mesh over the first `num_devices` devices (0: all)."""
    devices = jax.devices()
    n = num_devices or len(devices)
    if n > len(devices):
        raise ValueError(f"train: {n} devices requested, {len(devices)} available")
    return Mesh(np.asarray(devices[:n]), (AXIS,))


@dataclasses.dataclass(frozen=True)
class Trainer:
    """Static pieces of a training program; `iteration` is pure over `TrainState`."""

    env_params: E.EnvParams
    ppo: PPOConfig
    amp: AMPConfig
    num_envs: int
    mesh: Mesh

    def __post_init__(self):
        n_dev = self.mesh.devices.size
        if self.num_envs % n_dev:
            raise ValueError(f"env.num_envs={self.num_envs} must divide by the device count "
                             f"{n_dev}")
        batch = self.num_envs * self.ppo.unroll_length
        if self.num_envs % self.ppo.num_minibatches:
            raise ValueError(f"env.num_envs={self.num_envs} must divide by ppo.num_minibatches="
                             f"{self.ppo.num_minibatches} (a minibatch is a set of whole envs, "
                             f"{batch} samples per iteration)")
        if self.amp.enabled and self.amp.num_minibatches > self.num_envs * self.ppo.unroll_length:
            raise ValueError("amp.num_minibatches exceeds the number of policy samples per "
                             "iteration")

    # --- static helpers ---------------------------------------------------------------------
    @functools.cached_property
    def nets(self):
        st = self.env_params.static
        return ppo_networks_from_config(self.ppo, st.observation_size, st.action_size)

    @functools.cached_property
    def disc(self):
        return make_discriminator(tuple(self.amp.disc_sizes), self.amp.activation)

    @functools.cached_property
    def optimizer(self):
        return make_optimizer(self.ppo.learning_rate, self.ppo.max_grad_norm)

    @functools.cached_property
    def disc_optimizer(self):
        return make_optimizer(self.amp.learning_rate, self.amp.max_grad_norm)

    @property
    def dt(self) -> float:
        return self.env_params.static.control_dt

    def _normalize_obs(self, stats, obs, clip=None):
        """`clip` (traced) replaces the config's constant `ppo.obs_clip` when given. Training's
        own normalisation, on the TrainState with a sweep's traced clip; acting with an export
        or an evaluation goes through `rl.export.Inference`, which normalises the same way."""
        if not self.ppo.normalize_obs:
            return obs
        return N.normalize(stats, obs, clip=self.ppo.obs_clip if clip is None else clip)

    def _amp_stats_or_none(self, stats):
        return stats if self.amp.normalize_obs else None

    # --- init -----------------------------------------------------------------------------------
    def init(self, rng, env_params: E.EnvParams | None = None) -> TrainState:
        ep = self.env_params if env_params is None else env_params
        r_net, r_disc, r_env, r_state = jax.random.split(rng, 4)
        params = self.nets.init(r_net)
        K = self.amp.num_frames
        disc_params = self.disc.init(r_disc, jnp.zeros((1, K * AMP_DIM), jnp.float32))
        env_state = jax.vmap(E.reset, in_axes=(None, 0))(
            ep, jax.random.split(r_env, self.num_envs))
        past = A.reference_window(ep.lib, env_state.clip_id, env_state.time, K,
                                  self.dt)[..., :-1, :]
        return TrainState(
            params=params, opt_state=self.optimizer.init(params),
            disc_params=disc_params, disc_opt_state=self.disc_optimizer.init(disc_params),
            obs_stats=N.init((self.env_params.static.observation_size,)),
            amp_stats=N.init((AMP_DIM,)),
            replay=RB.init(self.amp.replay_size if self.amp.enabled else 1,
                           jax.ShapeDtypeStruct((K, AMP_DIM), jnp.float32)),
            env_state=env_state, amp_hist=A.history_init(env_state.amp_obs, K, past),
            rng=r_state, iteration=jnp.zeros((), jnp.int32))

    def env_snapshot(self, state: TrainState) -> E.EnvSnapshot:
        """The envs' snapshot [num_envs]: what a resumed run needs to continue their episodes."""
        return E.snapshot(state.env_state)

    def with_envs_from_snapshot(self, state: TrainState, snap: E.EnvSnapshot) -> TrainState:
        """`state` whose envs continue the episodes of `snap` (`E.from_snapshot`), their AMP
        histories rebuilt from the reference as at a reset (the K-1 frames before `time`).
        Under jit, so that leaves equal by construction (obs and final_obs) are distinct
        buffers, as the iteration's donation needs."""
        K = self.amp.num_frames

        def build(ep, snap):
            env_state = jax.vmap(E.from_snapshot, in_axes=(None, 0))(ep, snap)
            past = A.reference_window(ep.lib, env_state.clip_id, env_state.time, K,
                                      self.dt)[..., :-1, :]
            return env_state, A.history_init(env_state.amp_obs, K, past)

        env_state, amp_hist = jax.jit(build)(self.env_params, snap)
        return state._replace(env_state=env_state, amp_hist=amp_hist)

    # --- one iteration --------------------------------------------------------------------------
    def rollout(self, state: TrainState, rng, env_params: E.EnvParams | None = None,
                obs_clip=None):
        """`unroll_length` env steps with the current policy: (env_state, amp_hist, Transition).

        The physics runs under `shard_map`: each device steps its own envs with no collective
        inside MJX's solver loops (GSPMD partitioning of those loops deadlocks on the CPU
        backend). The action noise is drawn for the whole batch outside, so the rollout is the
        same function of the seed on any number of devices. `obs_clip` (traced, optional) replaces
        the config's observation clip.
        """
        ep = self.env_params if env_params is None else env_params
        T = self.ppo.unroll_length
        noise = jax.random.normal(rng, (T, self.num_envs, ep.static.action_size), jnp.float32)
        noise = jax.lax.with_sharding_constraint(noise, NamedSharding(self.mesh, P(None, AXIS)))
        K = self.amp.num_frames
        vstep = jax.vmap(E.step, in_axes=(None, 0, 0))

        def local(ep, params, obs_stats, env_state, hist, noise, *clip):
            clip = clip[0] if clip else None

            def body(carry, eps):
                env_state, hist = carry
                obs_n = self._normalize_obs(obs_stats, env_state.obs, clip)
                mean, log_std = self.nets.policy_apply(params.policy, obs_n)
                action = mean + jnp.exp(log_std) * eps
                logp = log_prob(action, mean, log_std)
                value = self.nets.value_apply(params.value, obs_n)
                nxt = vstep(ep, env_state, action)
                reset_past = A.reference_window(ep.lib, nxt.clip_id, nxt.time, K,
                                                self.dt)[..., :-1, :]
                sample, hist = A.history_step(hist, nxt.final_amp_obs, nxt.amp_obs, nxt.done,
                                              reset_past)
                tr = Transition(obs=env_state.obs, action=action, log_prob=logp, value=value,
                                reward=nxt.reward, terminated=nxt.terminated,
                                truncated=nxt.truncated, final_obs=nxt.final_obs,
                                amp_sample=sample,
                                metrics={**nxt.metrics,
                                         "episode_len": (env_state.steps + 1).astype(jnp.float32)})
                return (nxt, hist), tr

            (env_state, hist), traj = jax.lax.scan(body, (env_state, hist), noise)
            return env_state, hist, traj

        args = (ep, state.params, state.obs_stats, state.env_state, state.amp_hist, noise)
        specs = (P(), P(), P(), P(AXIS), P(AXIS), P(None, AXIS))
        if obs_clip is not None:
            args, specs = args + (obs_clip,), specs + (P(),)
        run = jax.shard_map(local, mesh=self.mesh, in_specs=specs,
                            out_specs=(P(AXIS), P(AXIS), P(None, AXIS)), check_vma=False)
        return run(*args)

    def iteration(self, state: TrainState, env_params: E.EnvParams | None = None,
                  hp: PPOHP | None = None, ahp: AMPHP | None = None):
        """One full PPO(+AMP) iteration. Returns (new state, metrics dict of scalars).

        `env_params` (default: the trainer's) is an argument so that the compiled program takes
        the model and motion library as inputs rather than baking them in as constants. `hp` /
        `ahp` (default: the config's, as constants) may be traced, so that a vmap over them runs
        a hyperparameter sweep in one program; the env's numeric hyperparameters are
        `env_params.hp`."""
        ep = self.env_params if env_params is None else env_params
        rng, r_roll = jax.random.split(state.rng)
        env_state, amp_hist, traj = self.rollout(state, r_roll, ep,
                                                 None if hp is None else hp.obs_clip)
        return self.learn(state._replace(rng=rng), env_state, amp_hist, traj, ep, hp, ahp)

    def iteration_many(self, states: TrainState, env_params: E.EnvParams, hps: MemberHP):
        """`iteration` vmapped over members: stacked states [B, ...] and hyperparameters [B]
        (the env's replace `env_params.hp`). Returns (states, metrics dict of [B] arrays)."""

        def one(state, hp):
            new, m = self.iteration(state, env_params.replace(hp=hp.env), hp.ppo, hp.amp)
            return with_shared_buffers(new, env_params), m

        return jax.vmap(one)(states, hps)

    def learn(self, state: TrainState, env_state, amp_hist, traj: Transition,
              env_params: E.EnvParams | None = None, hp: PPOHP | None = None,
              ahp: AMPHP | None = None):
        """Everything after the rollout: style reward, GAE, PPO epochs, discriminator,
        normalisers. Returns (new state with `env_state`/`amp_hist`, metrics). `hp`/`ahp` as in
        `iteration`."""
        ep = self.env_params if env_params is None else env_params
        obs_clip = None if hp is None else hp.obs_clip  # None: the config's constant
        amp_clip = self.amp.obs_clip if ahp is None else ahp.obs_clip
        hp = ppo_hparams(self.ppo) if hp is None else hp
        ahp = amp_hparams(self.amp) if ahp is None else ahp
        rng, r_ppo, r_amp = jax.random.split(state.rng, 3)
        T, Nenv = traj.reward.shape

        # Style reward and the total reward.
        amp_stats = self._amp_stats_or_none(state.amp_stats)
        if self.amp.enabled:
            x_pol = A.disc_input(amp_stats, traj.amp_sample, clip=amp_clip)
            logits = self.disc.apply(state.disc_params, x_pol)
            style = A.style_reward(logits, self.amp.loss)
            reward = traj.reward + ahp.reward_weight * style
        else:
            style = jnp.zeros_like(traj.reward)
            reward = traj.reward

        # Advantages.
        norm = functools.partial(self._normalize_obs, state.obs_stats, clip=obs_clip)
        final_values = self.nets.value_apply(state.params.value, norm(traj.final_obs))
        bootstrap = self.nets.value_apply(state.params.value, norm(env_state.obs))

        adv, targets = gae(reward, traj.value, final_values, bootstrap, traj.terminated,
                           traj.truncated, hp.gamma, hp.gae_lambda)

        # PPO epochs; a minibatch is a set of whole envs (all their time steps).
        batch = PPOBatch(obs=norm(traj.obs), action=traj.action, log_prob=traj.log_prob,
                         value=traj.value, advantage=adv, target=targets)
        batch = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), batch)  # [N, T, ...]
        M = self.ppo.num_minibatches
        grad_fn = jax.value_and_grad(
            lambda p, b: ppo_loss(p, self.nets, _flatten(b), hp, self.ppo.normalize_adv),
            has_aux=True)

        trust = self.ppo.kl_stop > 0  # static: the check costs a forward pass per minibatch

        def minibatch(carry, idx):
            params, opt_state, stopped = carry
            mb = jax.tree_util.tree_map(lambda x: x[idx], batch)
            (loss, terms), grads = grad_fn(params, mb)
            updates, opt_state = self.optimizer.update(grads, opt_state, params)
            new = optax.apply_updates(params, updates)
            applied = jnp.ones((), jnp.float32)
            if trust:  # keep the policy within kl_stop of the rollout policy on this minibatch
                flat = _flatten(mb)

                def kl_of(policy):
                    mean, log_std = self.nets.policy_apply(policy, flat.obs)
                    log_ratio = log_prob(flat.action, mean, log_std) - flat.log_prob
                    return jnp.mean(jnp.expm1(log_ratio) - log_ratio)

                # A backtracking line search, as TRPO's: the largest of the step, half of it,
                # a quarter, ... 1/4096 that stays inside (none: the step is undone). A step
                # that had to be shortened ends the policy's steps for this iteration.
                def kl_at(alpha):
                    return kl_of(jax.tree_util.tree_map(lambda o, n: o + alpha * (n - o),
                                                        params.policy, new.policy))

                fractions = jnp.asarray(BACKTRACK)
                inside = jax.vmap(kl_at)(fractions) <= hp.kl_stop
                alpha = jnp.where(stopped | ~jnp.any(inside), 0.0, fractions[jnp.argmax(inside)])
                new = new._replace(policy=jax.tree_util.tree_map(
                    lambda o, n: o + alpha * (n - o), params.policy, new.policy))
                applied = alpha.astype(jnp.float32)
                stopped = stopped | ~inside[0]
            return (new, opt_state, stopped), {**terms, "loss": loss,
                                               "grad_norm": _l2_norm(grads),
                                               "policy_step": applied}

        def epoch(carry, key):
            params, opt_state, was_stopped = carry
            perm = jax.random.permutation(key, Nenv).reshape(M, Nenv // M)
            (params, opt_state, stopped), terms = jax.lax.scan(
                minibatch, (params, opt_state, was_stopped), perm)
            if self.ppo.lr_schedule == "kl_adaptive":
                # The epoch whose step left the trust region counts as over the target (the step
                # was too large); the epochs after it, with the policy held, change nothing.
                kl = jnp.where(stopped & ~was_stopped, jnp.inf,
                               jnp.where(was_stopped, hp.kl_target, terms["approx_kl"].mean()))
                lr = kl_adaptive_lr(get_learning_rate(opt_state), kl,
                                    hp.kl_target, self.ppo.lr_factor, self.ppo.lr_min,
                                    self.ppo.lr_max)
                opt_state = set_learning_rate(opt_state, lr)
            return (params, opt_state, stopped), terms

        (params, opt_state, _), ppo_terms = jax.lax.scan(
            epoch, (state.params, state.opt_state, jnp.zeros((), bool)),
            jax.random.split(r_ppo, self.ppo.num_epochs))
        # The policy change this iteration made, exactly, on its own observations.
        flat_obs = batch.obs.reshape((-1,) + batch.obs.shape[2:])
        update_kl = jnp.mean(gaussian_kl(*self.nets.policy_apply(state.params.policy, flat_obs),
                                         *self.nets.policy_apply(params.policy, flat_obs)))

        # Discriminator.
        disc_params, disc_opt_state = state.disc_params, state.disc_opt_state
        new_amp_stats, replay = state.amp_stats, state.replay
        disc_metrics = {}
        if self.amp.enabled:
            pol = traj.amp_sample.reshape((T * Nenv,) + traj.amp_sample.shape[2:])
            disc_params, disc_opt_state, new_amp_stats, replay, disc_metrics = \
                self._disc_update(state, pol, r_amp, ep, ahp, amp_clip)

        obs_stats = state.obs_stats
        if self.ppo.normalize_obs:
            obs_stats = N.update(obs_stats, traj.obs)

        done = traj.terminated + traj.truncated
        n_done = jnp.maximum(done.sum(), 1.0)
        metrics = {f"env/{k}": v.mean() for k, v in traj.metrics.items()
                   if k != "episode_len"}
        metrics.update({
            "reward/task": traj.reward.mean(), "reward/style": style.mean(),
            "reward/total": reward.mean(),
            "episode/terminated_rate": traj.terminated.sum() / n_done,
            "episode/done_per_step": done.mean(),
            "episode/length": (traj.metrics["episode_len"] * done).sum() / n_done * self.dt,
            "ppo/lr": get_learning_rate(opt_state),
            "ppo/update_kl": update_kl,
            "value/mean": traj.value.mean(), "value/target": targets.mean(),
        })
        metrics.update({f"ppo/{k}": v.mean() for k, v in ppo_terms.items()})
        metrics.update({f"amp/{k}": v for k, v in disc_metrics.items()})
        new_state = TrainState(params=params, opt_state=opt_state, disc_params=disc_params,
                               disc_opt_state=disc_opt_state, obs_stats=obs_stats,
                               amp_stats=new_amp_stats, replay=replay, env_state=env_state,
                               amp_hist=amp_hist, rng=rng, iteration=state.iteration + 1)
        return new_state, metrics

    def _disc_update(self, state: TrainState, pol, rng, ep: E.EnvParams, ahp: AMPHP, obs_clip):
        """Discriminator epochs on reference positives vs current + replayed policy negatives."""
        cfg = self.amp
        n_pol = pol.shape[0]
        M = cfg.num_minibatches
        per_mb = n_pol // M
        n_replay = int(round(cfg.replay_fraction * per_mb))
        n_fresh = per_mb - n_replay
        r_ref, r_perm, r_rep, r_add = jax.random.split(rng, 4)
        refs = A.sample_reference(ep.lib, r_ref, cfg.batch_size * M * cfg.num_epochs,
                                  cfg.num_frames, self.dt)
        refs = refs.reshape((cfg.num_epochs, M, cfg.batch_size) + refs.shape[1:])
        amp_stats = state.amp_stats
        if cfg.normalize_obs:  # statistics of the features the discriminator sees, both sides
            amp_stats = N.update(N.update(amp_stats, pol), refs)
        stats = self._amp_stats_or_none(amp_stats)
        have_replay = state.replay.size > 0
        update = functools.partial(A.disc_update, apply_fn=self.disc.apply,
                                   optimizer=self.disc_optimizer, loss=cfg.loss)

        def minibatch(carry, xs):
            params, opt_state = carry
            idx, ref, key = xs
            fresh = pol[idx[:n_fresh]]
            replayed = RB.sample(state.replay, key, max(n_replay, 1))[:n_replay]
            neg = jnp.concatenate([fresh, replayed], axis=0)
            weight = jnp.concatenate([jnp.ones((n_fresh,)),
                                      jnp.where(have_replay, 1.0, 0.0) * jnp.ones((n_replay,))])
            x_pos = A.disc_input(stats, ref, clip=obs_clip)
            x_neg = A.disc_input(stats, neg, clip=obs_clip)
            params, opt_state, m = update(params, opt_state, x_pos, x_neg, ahp,
                                          neg_weight=weight)
            return (params, opt_state), m

        def epoch(carry, xs):
            refs_e, key = xs
            k_perm, k_rep = jax.random.split(key)
            perm = jax.random.permutation(k_perm, n_pol)[:M * per_mb].reshape(M, per_mb)
            return jax.lax.scan(minibatch, carry, (perm, refs_e, jax.random.split(k_rep, M)))

        (params, opt_state), m = jax.lax.scan(
            epoch, (state.disc_params, state.disc_opt_state),
            (refs, jax.random.split(r_perm, cfg.num_epochs)))
        replay = RB.add(state.replay, pol, rng=r_add, mode=cfg.replay_mode)
        return params, opt_state, amp_stats, replay, jax.tree_util.tree_map(jnp.mean, m)

    # --- compilation and sharding ---------------------------------------------------------------
    def shardings(self, state: TrainState):
        """NamedShardings for a state: leaves with a leading env axis split over AXIS."""
        split = NamedSharding(self.mesh, P(AXIS))
        whole = NamedSharding(self.mesh, P())

        def pick(x):
            return split if (hasattr(x, "shape") and x.ndim >= 1
                             and x.shape[0] == self.num_envs) else whole

        env = jax.tree_util.tree_map(pick, state.env_state)
        hist = jax.tree_util.tree_map(pick, state.amp_hist)
        rest = jax.tree_util.tree_map(lambda _: whole, state._replace(env_state=None,
                                                                      amp_hist=None))
        return rest._replace(env_state=env, amp_hist=hist)

    def place(self, state: TrainState) -> TrainState:
        return jax.device_put(state, self.shardings(state))

    def replicated_env_params(self, env_params: E.EnvParams | None = None) -> E.EnvParams:
        """The env params (MJX model, motion library, hyperparameters; default the trainer's)
        on every device."""
        ep = self.env_params if env_params is None else env_params
        return jax.device_put(ep, NamedSharding(self.mesh, P()))

    def compile(self, state: TrainState) -> "CompiledIteration":
        """jit(iteration) with the state's shardings in and out, its buffers donated, and the
        env params passed as a replicated argument."""
        sh = self.shardings(state)
        rep = NamedSharding(self.mesh, P())
        fn = jax.jit(lambda ep, s: self.iteration(s, ep), in_shardings=(rep, sh),
                     out_shardings=(sh, None), donate_argnums=(1,))
        return CompiledIteration(fn, self.replicated_env_params())

    def _one_device(self, what: str):
        if self.mesh.devices.size != 1:
            raise ValueError(f"{what}: several trainings in one program run on one device for "
                             f"now; got a mesh of {self.mesh.devices.size} devices "
                             f"(train.num_devices=1)")

    def init_many(self, rngs) -> TrainState:
        """Stacked states [B, ...], member b exactly `init_placed(rngs[b])` (one compile)."""
        self._one_device("init_many")
        states = [jax.device_get(self.init_placed(r)) for r in rngs]
        return self.place_many(E.stack(states))

    def place_many(self, states: TrainState) -> TrainState:
        """Stacked states (e.g. restored from a checkpoint) on the one device, replicated."""
        self._one_device("place_many")
        return jax.device_put(states, NamedSharding(self.mesh, P()))

    def compile_many(self, states: TrainState, hps: MemberHP) -> CompiledIteration:
        """jit(iteration_many) with the env params and the members' hyperparameters bound as
        arguments (traced: changing them does not recompile), the states' buffers donated."""
        self._one_device("compile_many")
        rep = NamedSharding(self.mesh, P())
        return CompiledIteration(self._jitted_many, (self.replicated_env_params(),
                                                     jax.device_put(hps, rep)))

    @functools.cached_property
    def _jitted_many(self):
        """One jit per trainer, so new hyperparameters of the same shapes reuse its cache."""
        rep = NamedSharding(self.mesh, P())
        return jax.jit(lambda bound, s: self.iteration_many(s, *bound), in_shardings=(rep, rep),
                       out_shardings=(rep, rep), donate_argnums=(1,))

    @functools.cached_property
    def _jitted_init(self):
        """(replicated env params, jit(init) placed on the mesh), built once per trainer."""
        ep = self.replicated_env_params()
        abstract = jax.eval_shape(self.init, jax.random.PRNGKey(0), ep)
        sh = self.shardings(abstract)
        rep = NamedSharding(self.mesh, P())
        return ep, jax.jit(lambda e, r: self.init(r, e), in_shardings=(rep, rep),
                           out_shardings=sh)

    def init_placed(self, rng) -> TrainState:
        """init under jit, placed on the mesh."""
        ep, fn = self._jitted_init
        return fn(ep, jax.device_put(rng, NamedSharding(self.mesh, P())))


class CompiledIteration:
    """`state -> (state, metrics)` with the env params (and, for `compile_many`, the members'
    hyperparameters) bound; `.lower(state).compile()` gives the ahead-of-time compiled form with
    the same call signature."""

    def __init__(self, fn, env_params, compiled=None):
        self._fn, self._ep, self._compiled = fn, env_params, compiled

    def __call__(self, state):
        if self._compiled is not None:
            return self._compiled(self._ep, state)
        return self._fn(self._ep, state)

    def with_env_params(self, env_params) -> "CompiledIteration":
        """The same program (compiled form included) bound to other env params of the same
        shapes (e.g. new clip start weights: no recompile); place them as `compile` did, with
        `Trainer.replicated_env_params`."""
        return CompiledIteration(self._fn, env_params, self._compiled)

    def lower(self, state):
        lowered = self._fn.lower(self._ep, state)
        outer = self

        class _Lowered:
            def compile(self):
                return CompiledIteration(outer._fn, outer._ep, lowered.compile())

        return _Lowered()

    def _cache_size(self) -> int:
        return self._fn._cache_size()


def _flatten(b):
    """[n, T, ...] minibatch of whole envs -> [n*T, ...] samples."""
    return jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), b)
