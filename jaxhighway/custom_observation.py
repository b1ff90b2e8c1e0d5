"""Your own observation: any pure function of the env state, in place of the configured one.

    env, params = jaxhighway.make("highway-v0")
    env = jaxhighway.with_observation(env, params, lambda state, params: state.vehicles.speed)
    obs, state = env.reset(key, params)            # obs: every vehicle's speed, (51,)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

The wrapped env keeps gymnax's contract (`reset`/`step` jitted at top level, traced into
the caller's `jit`/`vmap`/`scan` otherwise), its dynamics, rewards, auto-reset and
checked actions; only the observation changes, in `reset`, `step` and
`info["final_observation"]` alike (the last is your function of the pre-reset state, so
bootstrapping learners see the true next observation). The configured observation is
not computed: XLA drops it, as nothing reads it.

The function receives the `EnvState` (`state.vehicles`: positions, speeds, lanes, ... of
every vehicle, `jaxhighway.types.Vehicles`; `env.controlled`: the controlled vehicles'
slots) and the env's params, and may call the wrapped env's own `observe(state, params)`
to build on the configured observation. `examples/danger_space.py` is a worked example:
a discrete "danger" index for tabular Q-learning.
"""

from collections.abc import Callable
from typing import Any

import jax

from jaxhighway.env import Env
from jaxhighway.types import EnvState

ObservationFn = Callable[[EnvState, Any], jax.Array]


class CustomObservationEnv(Env):
    """`env` whose observation is `observe_fn(state, params)` (see the module docstring).

    Attributes:
        inner: the wrapped env.
        observe_fn: the observation function.
        observation_shape, observation_dtype: of `observe_fn`'s output, evaluated once
            (abstractly, nothing runs) on a reset state.
    """

    def __init__(self, env: Env, params: Any, observe_fn: ObservationFn):
        if not isinstance(env, Env):
            raise ValueError(f"env must be a jaxhighway env (jaxhighway.make); got {env!r}")
        if not callable(observe_fn):
            raise ValueError(f"observe_fn must be a function (state, params) -> array; got "
                             f"{observe_fn!r}")  # fmt: skip
        self.inner = env
        self.observe_fn = observe_fn
        super().__init__(env.env_config, env.config, env.checked, env.bit_exact)
        out = jax.eval_shape(lambda k, p: self.reset_env(k, p)[0], jax.random.key(0), params)
        if not isinstance(out, jax.ShapeDtypeStruct):
            raise ValueError(
                f"observe_fn must return one array; it returned {jax.tree.structure(out)}"
            )
        self.observation_dtype = out.dtype
        self._observation_shape = tuple(out.shape)

    def _key(self):
        return (type(self), self.inner._key(), self.observe_fn)

    @property
    def observation_shape(self) -> tuple[int, ...]:
        return self._observation_shape

    def observe(self, state: EnvState, params: Any = None) -> jax.Array:
        return self.observe_fn(state, params)

    def reset_env(self, key: jax.Array, params: Any) -> tuple[jax.Array, EnvState]:
        _, state = self.inner.reset_env(key, params)
        return self.episode_start(state, params)

    def episode_start(self, state: EnvState, params: Any) -> tuple[jax.Array, EnvState]:
        """(obs, state) of an episode starting at the wrapped env's `state`."""
        return self.observe(state, params), state

    def _step_env(self, key, state, action, params, device_checks: bool):
        _, state, reward, terminated, truncated, info = self.inner._step_env(
            key, state, action, params, device_checks
        )
        return self.observe(state, params), state, reward, terminated, truncated, info

    def __getattr__(self, name: str):
        # The rest of the wrapped env's API (episode_step_bound, lanes, ...).
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


def with_observation(env: Env, params: Any, observe_fn: ObservationFn) -> CustomObservationEnv:
    """`env` with `observe_fn(state, params)` as its observation (`params`: the env's, to
    find the observation's shape and dtype).

    Raises:
        ValueError: `env` is not a jaxhighway env, `observe_fn` not callable or not
            returning one array.
    """
    return CustomObservationEnv(env, params, observe_fn)
