"""gymnax-shaped envs, so that gymnax clients (rejax, PureJaxRL, gymnax's own wrappers) run
unchanged.

    env, env_params = GymnaxHighway.make("highway-fast-v0")        # gymnax 1.x
    obs, state = env.reset(key, env_params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, env_params)

    env, env_params = GymnaxLegacyHighway.make("highway-fast-v0")  # gymnax 0.x
    obs, state, reward, done, info = env.step(key, state, action, env_params)

Both `step`s auto-reset (the returned obs is the next episode's first when the episode
ends) and are the wrapped jaxhighway env's `step` (its `step_auto_reset`); `info` adds
"terminated", "truncated" and "final_observation" (the pre-reset obs), and the legacy one
`done = terminated | truncated` and "discount" (1 - terminated). `reset_env`/`step_env` are
the un-jitted, non-resetting versions, with the return shape of each gymnax version's
`step_env`. `env_params` is jaxhighway's `EnvParams`, whose `max_steps_in_episode` (the time
limit in steps, derived from `duration`) gymnax clients read;
`params.replace(max_steps_in_episode=k)` sets the duration that truncates after k steps.

With gymnax installed (the optional `gymnax` extra), both classes subclass
`gymnax.environments.environment.Environment` and their spaces are gymnax's `Box` and
`Discrete`, so clients' `isinstance` checks pass; without it, this module still works
with a plain base class and the duck-typed spaces of `jaxhighway.adapters.spaces`.
"""

from typing import Any

import jax.numpy as jnp
from jax import Array

import jaxhighway
from jaxhighway.params import EnvParams
from jaxhighway.types import EnvState


class PlainEnvironment:
    """Base class when gymnax is not installed: gymnax's `Environment` API is implemented
    by the subclasses themselves, so nothing is needed from a base."""


# The one place that chooses gymnax's classes or our own.
try:
    from gymnax.environments.environment import Environment
    from gymnax.environments.spaces import Box, Discrete

    HAS_GYMNAX = True
except ImportError:
    from jaxhighway.adapters.spaces import Box, Discrete

    Environment = PlainEnvironment
    HAS_GYMNAX = False


def _info(info: dict, terminated: Array, truncated: Array) -> dict:
    """jaxhighway's info plus the keys gymnax 1.x's `step` adds."""
    return {**info, "terminated": terminated, "truncated": truncated}


def _gymnax1(obs, state, reward, terminated, truncated, info):
    """jaxhighway's 6-tuple as gymnax 1.x's `step` returns it."""
    return obs, state, reward, terminated, truncated, _info(info, terminated, truncated)


def _gymnax0(obs, state, reward, terminated, truncated, info):
    """jaxhighway's 6-tuple as gymnax 0.x's 5-tuple; "discount" is 0 only on termination
    (a truncated episode still bootstraps)."""
    discount = 1.0 - terminated.astype(jnp.float32)
    info = {**_info(info, terminated, truncated), "discount": discount}
    return obs, state, reward, terminated | truncated, info


class _GymnaxBase(Environment):
    """What both gymnax shapes share: construction, params, spaces and reset.

    Hashed by identity (gymnax code jits with the env as a static argument). Single- or
    multi-agent: with a multi-agent config, reward, terminated, truncated and done get a
    leading agent axis.
    """

    def __init__(self, env_id: str = "highway-v0", config: dict | None = None):
        self.env, self._default_params = jaxhighway.make(env_id, config)
        self.config = self.env.config
        self.env_id = env_id

    @classmethod
    def make(cls, env_id: str = "highway-v0", config: dict | None = None):
        """(env, default_params), like `gymnax.make`."""
        env = cls(env_id, config)
        return env, env.default_params

    @property
    def default_params(self) -> EnvParams:
        return self._default_params

    @property
    def name(self) -> str:
        return f"jaxhighway/{self.env_id}"

    @property
    def num_actions(self) -> int:
        return self.env.num_actions

    def observation_space(self, params: EnvParams | None = None) -> Box:
        """The observation, with an agent axis first in multi-agent mode; bounded as
        highway-env declares it (Kinematics, OccupancyGrid: unbounded; TimeToCollision:
        [0, 1]; an OccupancyGrid `as_image`: uint8 [0, 255])."""
        c = self.env.env_config
        low, high = c.observation_bounds
        return Box(low, high, self.env.observation_shape, jnp.dtype(c.observation_dtype))

    def action_space(self, params: EnvParams | None = None) -> Discrete | Box:
        """Discrete ids (DiscreteMetaAction, DiscreteAction), or ContinuousAction's
        [-1, 1] vectors (`env.action_shape`); per agent with a multi-agent config."""
        if self.env.env_config.action_type == "ContinuousAction":
            return Box(-1.0, 1.0, self.env.action_shape, jnp.float32)
        return Discrete(self.env.num_actions)

    # `reset`/`step` call the env's own, which are jitted with XLA's CPU options at top
    # level and traced into a caller's jit/vmap/scan (a jit with options cannot be nested,
    # so gymnax's `jit(static self)` would lose them).
    def reset(self, key: Array, params: EnvParams | None = None) -> tuple[Array, EnvState]:
        """Sample a new episode."""
        return self.env.reset(key, self.default_params if params is None else params)

    def step(self, key: Array, state: EnvState, action: Array, params: EnvParams | None = None):
        """One step with auto-reset, in this gymnax version's shape."""
        params = self.default_params if params is None else params
        return self._shape(*self.env.step(key, state, action, params))

    def reset_env(self, key: Array, params: EnvParams) -> tuple[Array, EnvState]:
        return self.env.reset_env(key, params)

    def is_truncated(self, state: EnvState, params: EnvParams) -> Array:
        """The time limit (gymnax's default compares `state.time`, which is in seconds
        here, with a step count)."""
        return state.time >= params.duration

    @staticmethod
    def _shape(obs, state, reward, terminated, truncated, info):
        """jaxhighway's 6-tuple in this gymnax version's `step` shape."""
        raise NotImplementedError


class GymnaxHighway(_GymnaxBase):
    """gymnax 1.x `Environment`: `step` returns (obs, state, reward, terminated, truncated,
    info), `step_env` returns (obs, state, reward, terminated, info) without auto-reset,
    with "truncated" in info."""

    def step_env(
        self, key: Array, state: EnvState, action: Array, params: EnvParams
    ) -> tuple[Array, EnvState, Array, Array, dict[str, Any]]:
        obs, state, reward, terminated, truncated, info = self.env.step_env(
            key, state, action, params
        )
        return obs, state, reward, terminated, _info(info, terminated, truncated)

    _shape = staticmethod(_gymnax1)


class GymnaxLegacyHighway(_GymnaxBase):
    """gymnax 0.x `Environment` (as PureJaxRL and rejax unpack it): `step` and `step_env`
    return (obs, state, reward, done, info) with `done = terminated | truncated`."""

    def step_env(
        self, key: Array, state: EnvState, action: Array, params: EnvParams
    ) -> tuple[Array, EnvState, Array, Array, dict[str, Any]]:
        return _gymnax0(*self.env.step_env(key, state, action, params))

    _shape = staticmethod(_gymnax0)
