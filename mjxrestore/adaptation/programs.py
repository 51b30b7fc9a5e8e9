"""The compiled programs of adaptation, vmapped over slots (one clip each): the training states'
start, one PPO iteration, the deterministic evaluation rollout, the admission of new clips into
slots, and `SlotPrograms`, which binds them to one call's env params and slots for the host loop.

The jitted functions are pure, their static part a `Spec` equal by value, so a later call with
the same settings and padded length reuses what this process compiled.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjxrestore.adaptation.settings import expand_to
from mjxrestore.env import imitation as E
from mjxrestore.metrics.imitation import tracked_share
from mjxrestore.rl import evaluate as EV
from mjxrestore.rl.export import Inference, PolicyParams
from mjxrestore.rl.trainer import Trainer, with_shared_buffers


@dataclasses.dataclass(frozen=True, eq=False)
class Spec:
    """The static part of the adaptation programs: the trainer (its configs, env statics and env
    count; the env params and libraries are traced arguments) and the evaluation's length and
    failure threshold. Equal by value, so that a later `adapt` call with the same settings and
    bucket reuses the programs compiled in this process (jit caches on static arguments)."""

    trainer: Trainer
    eval_steps: int
    threshold: float

    @functools.cached_property
    def key(self) -> str:
        t = self.trainer
        return repr((t.ppo, t.amp, t.num_envs, t.env_params.static, t.mesh.devices.tolist(),
                     self.eval_steps, self.threshold))

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, Spec) and other.key == self.key


@functools.partial(jax.jit, static_argnums=(0,))
def init_states(spec: Spec, env_params, libs, keys):
    """Fresh training states [C, ...], one per clip library of `libs` [C, ...]."""
    return jax.vmap(lambda lib, k: spec.trainer.init(k, env_params.replace(lib=lib)))(libs, keys)


@functools.partial(jax.jit, static_argnums=(0,), donate_argnums=(1,))
def restart_adam(spec: Spec, states, mask):
    """The optimiser state of the clips of `mask` [C] started afresh for their current
    parameters; the others' kept."""

    def restart(m, params, opt):
        return jax.tree_util.tree_map(lambda n, o: jnp.where(m, n, o),
                                      spec.trainer.optimizer.init(params), opt)

    return states._replace(opt_state=jax.vmap(restart)(mask, states.params, states.opt_state))


@functools.partial(jax.jit, donate_argnums=(3,))
def select_slots(env_params, mask, fresh, states):
    """`states` [C, ...] with the clips of `mask` [C] replaced by `fresh` (a new clip's start
    in that slot); MuJoCo Warp's shared buffers stay unbatched (`E.select`)."""

    def pick(m, f, s):
        return with_shared_buffers(E.select(m, f, s), env_params)

    return jax.vmap(pick)(mask, fresh, states)


@functools.partial(jax.jit, static_argnums=(0,), donate_argnums=(3,))
def train_step(spec: Spec, env_params, libs, states, frozen, warmup):
    """One adaptation iteration of every clip (see `adaptation_step`); `frozen` and `warmup`
    are per clip [C]."""
    return jax.vmap(adaptation_step(spec.trainer), in_axes=(None, 0, 0, 0, 0))(
        env_params, libs, states, frozen, warmup)


@functools.partial(jax.jit, static_argnums=(0,))
def evaluate_slots(spec: Spec, env_params, libs, states, keys):
    """Every clip's deterministic rollout from frame 0 (see `evaluation`)."""
    run = evaluation(spec.trainer, spec.eval_steps, spec.threshold)
    return jax.vmap(run, in_axes=(None, 0, 0, 0))(env_params, libs, states, keys)


def adaptation_step(base: Trainer):
    """(env_params, lib, state, frozen, warmup) -> (state, metrics): one PPO iteration of one
    clip. `frozen` (the clip already succeeded) keeps the whole state; `warmup` (critic
    warm-up) keeps the policy and its observation normaliser, so only the value function
    learns. Logs the L2 norm of the policy's and the value function's parameter change."""

    def change(old, new):
        sq = jax.tree_util.tree_map(lambda o, n: jnp.sum(jnp.square(n - o)), old, new)
        return jnp.sqrt(sum(jax.tree_util.tree_leaves(sq)))

    def step(ep, lib, state, frozen, warmup):
        new, m = base.iteration(state, ep.replace(lib=lib))
        new = with_shared_buffers(new, ep)
        hold = lambda o, n: jnp.where(warmup, o, n)  # noqa: E731
        new = new._replace(
            params=new.params._replace(policy=jax.tree_util.tree_map(
                hold, state.params.policy, new.params.policy)),
            obs_stats=jax.tree_util.tree_map(hold, state.obs_stats, new.obs_stats))
        new = E.select(frozen, state, new)
        m = dict(m)
        m["adapt/policy_update"] = change(state.params.policy, new.params.policy)
        m["adapt/value_update"] = change(state.params.value, new.params.value)
        return new, m

    return step


def evaluation(base: Trainer, steps: int, threshold: float):
    """(env_params, lib, state, key) -> (imitation metrics, qpos [steps + 1, 76]): the
    deterministic rollout of one clip's controller from frame 0 over the padded length; failure
    = mean joint error above `threshold` metres."""
    inference = Inference.of_config(base.nets, base.ppo)

    def run(ep, lib, state, key):
        out = EV.rollout(ep.replace(lib=lib), inference, PolicyParams.of_state(state),
                         jnp.zeros((1,), jnp.int32), steps, key)
        m, mask = EV.tracking_metrics(out, lib, steps, threshold)
        m = {k: v[0] for k, v in m.items()}
        # The residual root force the rollout used (N) over the clip's steps: what held the body
        # up or pushed it along, which the restored motion does not show.
        valid = mask[0, 1:]
        force = out["residual_force"][:, 0]
        m["residual_force_mean"] = jnp.sum(force * valid) / jnp.maximum(jnp.sum(valid), 1.0)
        m["residual_force_max"] = jnp.max(force * valid)
        return m, out["qpos"][:, 0]

    return run


def stack_libraries(libs: Sequence) -> Any:
    """The clip libraries of the slots, stacked [S, ...] (the programs' `libs` argument)."""
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *libs)


@dataclasses.dataclass(frozen=True, eq=False)
class SlotPrograms:
    """The programs bound to one call, for its host loop: its Spec, env params, slot count and
    per-slot keys (training, evaluation), and the pretrained controller every slot starts from
    (host arrays [S, ...] in the adaptation network's shapes; None: a fresh policy). Made, with
    the first states, by `start`.

    The step's outputs carry the mesh's shardings and the initial states do not: every call
    places the states on one device the same way (canonical single-device placement), so that
    the initial states and the step's own outputs hit one compiled program (the evaluation would
    otherwise compile twice, once inside the loop)."""

    spec: Spec
    env_params: Any
    num_slots: int
    keys: Any
    eval_keys: Any
    device: Any
    pretrained: PolicyParams | None

    @classmethod
    def start(cls, spec: Spec, env_params, libs, num_slots: int, seed: int, policy):
        """(programs, first states [S, ...]) for `num_slots` slots of the stacked `libs`, from
        `policy` (the PolicyParams of the policy export, or None for a fresh policy).

        Every clip gets the same seed: clips are independent problems, and so a clip's result
        does not depend on the batch it is adapted in (adapt_many([a, b])[0] starts as adapt(a)
        does)."""
        per_slot = lambda x: jnp.broadcast_to(x, (num_slots,) + jnp.shape(x))  # noqa: E731
        keys = per_slot(jax.random.PRNGKey(seed))
        states = init_states(spec, env_params, libs, keys)
        pretrained = None
        if policy is not None:
            one = jax.tree_util.tree_map(lambda x: np.asarray(x[0]),
                                         PolicyParams.of_state(states))
            # Host arrays: `restart_adam` donates its input, and these seed every later slot too.
            pretrained = jax.tree_util.tree_map(
                lambda x: np.broadcast_to(x, (num_slots,) + np.shape(x)), expand_to(policy, one))
        programs = cls(spec, env_params, num_slots, keys, per_slot(jax.random.PRNGKey(0)),
                       jax.devices()[0], pretrained)
        return programs, programs.from_start(states)

    def from_start(self, fresh):
        """Fresh states with the pretrained controller in every slot and Adam started anew."""
        if self.pretrained is None:
            return fresh
        p = self.pretrained
        return restart_adam(self.spec, fresh._replace(
            params=fresh.params._replace(policy=p.policy, value=p.value),
            obs_stats=p.obs_stats), jnp.ones((self.num_slots,), bool))

    def admit(self, states, libs, new: Sequence[int]):
        """`states` with the slots `new` started afresh on their (new) clips of `libs`."""
        mask = jnp.asarray(np.isin(np.arange(self.num_slots), new))
        fresh = self.from_start(init_states(self.spec, self.env_params, libs, self.keys))
        return select_slots(self.env_params, mask, fresh, jax.device_put(states, self.device))

    def evaluate(self, states, libs):
        """(imitation metrics [S], qpos [S, steps + 1, 76] on the host) of every slot's
        deterministic rollout from frame 0."""
        m, qpos = evaluate_slots(self.spec, self.env_params, libs,
                                 jax.device_put(states, self.device), self.eval_keys)
        return m, np.asarray(qpos)

    def step(self, states, libs, frozen: np.ndarray, warmup: np.ndarray):
        """One adaptation iteration of every slot; `frozen`, `warmup` [S] host masks."""
        return train_step(self.spec, self.env_params, libs, jax.device_put(states, self.device),
                          jnp.asarray(frozen), jnp.asarray(warmup))

    def restart_optimizer(self, states, mask: np.ndarray):
        """The optimiser state of the slots of `mask` started afresh (see `restart_adam`)."""
        return restart_adam(self.spec, states, jnp.asarray(mask))


def host_policies(states, clips: Sequence[int]) -> list[PolicyParams]:
    """Host copies of the controllers (PolicyParams) of `clips` of a batch of
    states: only those are gathered and transferred (a batch's parameters can be large), and
    copied, since the next step donates and reuses the states' buffers."""
    idx = jnp.asarray(clips, jnp.int32)
    host = jax.device_get(jax.tree_util.tree_map(lambda x: x[idx],
                                                 PolicyParams.of_state(states)))
    return [jax.tree_util.tree_map(lambda x, i=i: np.array(x[i]), host) for i in range(len(clips))]


def read_evaluations(m_eval, clips, iteration) -> list[dict]:
    """Per-clip evaluation dicts (with the keys the best evaluation is chosen by) from a vmapped
    evaluation; `iteration`: one for all clips or one per clip."""
    success = np.asarray(m_eval["success"]) > 0.5
    fail = np.asarray(m_eval["fail_frame"])
    mpjpe = np.asarray(m_eval["mpjpe_g"])
    f_mean = np.asarray(m_eval["residual_force_mean"])
    f_max = np.asarray(m_eval["residual_force_max"])
    its = np.broadcast_to(np.asarray(iteration, int), (len(clips),))
    return [{"iteration": int(its[c]), "success": bool(success[c]),
             "tracked": tracked_share(int(fail[c]), clip.num_frames),
             "fail_frame": int(fail[c]), "mpjpe_g": float(mpjpe[c]),
             "residual_force_mean_n": float(f_mean[c]), "residual_force_max_n": float(f_max[c])}
            for c, clip in enumerate(clips)]
