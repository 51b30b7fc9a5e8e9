"""The imitation env behind Brax's `Env`/`State` interface, so Brax tooling (wrappers, evaluators,
rendering of `pipeline_state`) can drive it. A thin adapter: it holds the params and calls the pure
functions; `State.info["env_state"]` carries the full `EnvState`, `info["truncation"]` follows Brax's
convention."""

from __future__ import annotations

import jax
from brax.envs.base import Env, State

from mjxrestore.env import imitation


class ImitationEnv(Env):
    """`ImitationEnv(params)`; `reset(rng)` and `step(state, action)` are unbatched, like Brax envs
    (wrap with `jax.vmap` or Brax's `VmapWrapper`)."""

    def __init__(self, params: imitation.EnvParams):
        self._params = params

    @property
    def params(self) -> imitation.EnvParams:
        return self._params

    def _to_brax(self, s: imitation.EnvState) -> State:
        return State(pipeline_state=s.data, obs=s.obs, reward=s.reward, done=s.done,
                     metrics=dict(s.metrics),
                     info={"env_state": s, "truncation": s.truncated, "clip_id": s.clip_id,
                           "time": s.time})

    def reset(self, rng: jax.Array) -> State:
        return self._to_brax(imitation.reset(self._params, rng))

    def step(self, state: State, action: jax.Array) -> State:
        return self._to_brax(imitation.step(self._params, state.info["env_state"], action))

    @property
    def observation_size(self) -> int:
        return self._params.static.observation_size

    @property
    def action_size(self) -> int:
        return self._params.static.action_size

    @property
    def backend(self) -> str:
        return f"mjx-{self._params.static.impl}"
