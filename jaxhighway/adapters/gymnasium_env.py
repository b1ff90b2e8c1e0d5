"""Gymnasium adapters: `JaxHighwayEnv` (one env, a drop-in for highway-env's) and
`JaxHighwayVectorEnv` (a batch of envs stepped by one jitted, vmapped call; NumPy in and
out, `AutoresetMode.SAME_STEP`).

Both use highway-env's spaces: Kinematics observations `Box(-inf, inf, (V, F), float32)`
and `Discrete(5)` DiscreteMetaAction ids (DiscreteAction: `Discrete(n)`; ContinuousAction:
`Box(-1, 1, (2,) or (1,), float32)`); with MultiAgentObservation/MultiAgentAction the
single env uses `Tuple` spaces of those, as highway-env does (reward and termination are
then agent 0's and the episode's, again as highway-env).

    env = gymnasium.make("jaxhighway/highway-v0", config={"lanes_count": 3})
    envs = gymnasium.make_vec("jaxhighway/highway-fast-v0", num_envs=8)
"""

from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import jaxhighway
from jaxhighway.adapters._common import jitted
from jaxhighway.straight_road_env import HighwayEnv
from jaxhighway.utils import compiler_options


def single_spaces(env: HighwayEnv) -> tuple[spaces.Space, spaces.Space]:
    """highway-env's observation and action spaces for one controlled vehicle."""
    c = env.env_config
    low, high = c.observation_bounds
    obs = spaces.Box(low, high, c.single_observation_shape, c.observation_dtype)
    if c.action_type == "ContinuousAction":
        return obs, spaces.Box(-1.0, 1.0, (c.action_size,), np.float32)
    return obs, spaces.Discrete(env.num_actions)


def _no_render(render_mode: str | None) -> None:
    if render_mode is not None:
        raise NotImplementedError(
            f"render_mode={render_mode!r} is not supported by this adapter; render states "
            "with jaxhighway.render"
        )


def _key_from(np_random: np.random.Generator) -> jax.Array:
    return jax.random.key(int(np_random.integers(2**31 - 1)))


def _check_actions(action, shape: tuple[int, ...], env: HighwayEnv) -> np.ndarray:
    """`action` as the array of `shape` the jax env takes (ids, or ContinuousAction's
    vectors: then `shape` ends with the vector length); ValueError otherwise."""
    c = env.env_config
    if c.action_type == "ContinuousAction":
        a = np.asarray(action)
        if a.shape != shape and a.size == int(np.prod(shape)):
            a = a.reshape(shape)
        if a.shape != shape or not np.issubdtype(a.dtype, np.number):
            raise ValueError(f"action {action!r}: expected numbers in [-1, 1] of shape {shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action {action!r}: must be finite")
        return a
    n = env.num_actions
    a = np.asarray(action)
    if a.shape != shape and a.size == int(np.prod(shape)):
        a = a.reshape(shape)
    if a.shape != shape or not (np.issubdtype(a.dtype, np.integer) or a.dtype == bool):
        if a.shape == shape and np.issubdtype(a.dtype, np.floating) and np.all(a == np.round(a)):
            a = a.astype(np.int64)
        else:
            raise ValueError(f"action {action!r}: expected integers of shape {shape}")
    if np.any((a < 0) | (a >= n)):
        raise ValueError(f"action {action!r} out of range: {c.action_type} ids are 0..{n - 1}")
    return a.astype(np.int32)


class JaxHighwayEnv(gym.Env):
    """One jaxhighway env behind the Gymnasium API (no auto-reset: call `reset`).

    Args:
        env_id: "highway-v0" or "highway-fast-v0".
        config: highway-env config dict (see `jaxhighway.make`); `self.config` is the
            resolved dict.
        render_mode: None, or "rgb_array": `render()` returns the current frame from
            `jaxhighway.render` (uint8 (screen_height, screen_width, 3), camera on
            controlled vehicle 0, highway-env's look).

    `reset(seed=s)` draws the episode from `jax.random.key(s)`: the same seed gives the same
    episode. Observations are float32 NumPy arrays (uint8 for an OccupancyGrid `as_image`,
    as highway-env's); actions are ints or NumPy ints.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(
        self, env_id: str = "highway-v0", config: dict | None = None, render_mode: str | None = None
    ):
        if render_mode not in (None, "rgb_array"):
            raise NotImplementedError(
                f"render_mode={render_mode!r} is not supported; allowed: None, 'rgb_array'"
            )
        self.render_mode = render_mode
        self.jax_env, self.params = jaxhighway.make(env_id, config)
        self.config = self.jax_env.config
        self.metadata = {**self.metadata, "render_fps": self.jax_env.env_config.policy_frequency}
        self._render_fn = jax.jit(
            lambda state, params: jaxhighway.render(state, self.jax_env, params=params)
        )
        obs, act = single_spaces(self.jax_env)
        k = self.jax_env.num_agents
        self._multi_obs = self.jax_env.multi_agent
        self._multi_act = self.jax_env.env_config.multi_agent_action
        self.observation_space = spaces.Tuple([obs] * k) if self._multi_obs else obs
        self.action_space = spaces.Tuple([act] * k) if self._multi_act else act
        self._reset_fn, self._step_fn = jitted(self.jax_env)
        self._key: jax.Array | None = None
        self._state = None

    def _obs(self, obs) -> np.ndarray | tuple:
        obs = np.asarray(obs, self.jax_env.env_config.observation_dtype)
        return tuple(obs) if self._multi_obs else obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._key = jax.random.key(seed)
        elif self._key is None:
            self._key = _key_from(self.np_random)
        self._key, key = jax.random.split(self._key)
        obs, self._state = self._reset_fn(key, self.params)
        return self._obs(obs), {}

    def render(self) -> np.ndarray | None:
        """The current frame (uint8 (H, W, 3)) with render_mode="rgb_array", else None."""
        if self.render_mode is None or self._state is None:
            return None
        return np.asarray(self._render_fn(self._state, self.params))

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        shape = self.jax_env.action_shape
        a = _check_actions(action, shape, self.jax_env)
        # Dynamics are deterministic: step_env ignores its key.
        obs, self._state, reward, terminated, truncated, info = self._step_fn(
            self._key, self._state, a, self.params
        )
        obs, reward, terminated, truncated, info, time = jax.device_get(
            (obs, reward, terminated, truncated, info, self._state.time)
        )
        out = {
            "speed": info["speed"],
            "crashed": info["crashed"],
            "action": action,
            "rewards": info["rewards"],
        }
        if self._multi_obs:
            # highway-env: reward and termination of the first controlled vehicle, the
            # episode ends as `multi_agent_termination` says, truncation at the time limit.
            out = {k: (v[0] if k in ("speed", "crashed") else v) for k, v in out.items()}
            out["rewards"] = {k: float(v[0]) for k, v in info["rewards"].items()}
            out["agents_rewards"] = tuple(float(r) for r in reward)
            out["agents_terminated"] = tuple(bool(t) for t in terminated)
            reward = reward[0]
            terminated = info["episode_terminated"]
            truncated = np.asarray(time >= np.asarray(self.params.duration))
        out["speed"], out["crashed"] = float(out["speed"]), bool(out["crashed"])
        out["rewards"] = {k: float(v) for k, v in out["rewards"].items()}
        return self._obs(obs), float(reward), bool(terminated), bool(truncated), out


def _batched(env: HighwayEnv):
    opts = compiler_options()

    def reset(keys, params):
        return jax.vmap(env.reset_env, in_axes=(0, None))(keys, params)

    def step(key, state, action, params):
        key, sub = jax.random.split(key)
        keys = jax.random.split(sub, action.shape[0])
        step_fn = jax.vmap(env.step_auto_reset, in_axes=(0, 0, 0, None))
        obs, state, reward, terminated, truncated, info = step_fn(keys, state, action, params)
        out = (obs, reward, terminated, truncated, info["done"], info["final_observation"])
        extra = {"speed": info["speed"], "crashed": info["crashed"], "rewards": info["rewards"]}
        return key, state, out, extra

    return jax.jit(reset, compiler_options=opts), jax.jit(step, compiler_options=opts)


_BATCHED: dict = {}


class JaxHighwayVectorEnv(VectorEnv):
    """`num_envs` jaxhighway envs stepped together on the default JAX device.

    Autoreset mode: `AutoresetMode.SAME_STEP` (`metadata["autoreset_mode"]`). When env `i`
    ends, `step` returns its first observation of the next episode, and the last one of the
    finished episode in `infos["final_obs"][i]` (an object array, None elsewhere, masked by
    `infos["_final_obs"]`), with its info in `infos["final_info"]`. Single-agent configs only
    (multi-agent: use the PettingZoo or JaxMARL adapters).

    Args:
        num_envs: batch size.
        env_id, config: as `jaxhighway.make`.
        render_mode: must be None.

    `reset(seed=s)` gives reproducible batches; `seed` may also be a list, one per env.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        env_id: str = "highway-v0",
        config: dict | None = None,
        render_mode: str | None = None,
    ):
        _no_render(render_mode)
        self.render_mode = None
        self.jax_env, self.params = jaxhighway.make(env_id, config)
        if self.jax_env.multi_agent or self.jax_env.env_config.multi_agent_action:
            raise NotImplementedError(
                "JaxHighwayVectorEnv supports single-agent configs only; for multi-agent "
                "use jaxhighway.adapters.JaxHighwayParallelEnv or JaxMARLHighway"
            )
        self.config = self.jax_env.config
        self.num_envs = int(num_envs)
        self.single_observation_space, self.single_action_space = single_spaces(self.jax_env)
        self._obs_dtype = self.jax_env.env_config.observation_dtype
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        if self.jax_env not in _BATCHED:
            _BATCHED[self.jax_env] = _batched(self.jax_env)
        self._reset_fn, self._step_fn = _BATCHED[self.jax_env]
        self._key: jax.Array | None = None
        self._state = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if isinstance(seed, list | tuple):
            if len(seed) != self.num_envs:
                raise ValueError(f"{len(seed)} seeds given for {self.num_envs} envs")
            super().reset(seed=seed[0])
            # Env i starts as `JaxHighwayEnv.reset(seed=seed[i])` does.
            keys = jnp.stack([jax.random.split(jax.random.key(s))[1] for s in seed])
            self._key = jax.random.fold_in(jax.random.key(seed[0]), self.num_envs)
        else:
            super().reset(seed=seed)
            if seed is not None:
                self._key = jax.random.key(seed)
            elif self._key is None:
                self._key = _key_from(self.np_random)
            self._key, sub = jax.random.split(self._key)
            keys = jax.random.split(sub, self.num_envs)
        obs, self._state = self._reset_fn(keys, self.params)
        return np.asarray(obs, self._obs_dtype), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        shape = (self.num_envs, *self.single_action_space.shape)
        a = _check_actions(actions, shape, self.jax_env)
        self._key, self._state, out, extra = self._step_fn(self._key, self._state, a, self.params)
        (obs, reward, terminated, truncated, done, final_obs), extra = jax.device_get((out, extra))
        infos = self._infos(extra)
        if done.any():
            final = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final[i] = np.asarray(final_obs[i], self._obs_dtype)
            infos["final_obs"], infos["_final_obs"] = final, done
            infos["final_info"], infos["_final_info"] = self._infos(extra, done), done
        return (
            np.asarray(obs, self._obs_dtype),
            np.asarray(reward, np.float64),
            np.asarray(terminated, bool),
            np.asarray(truncated, bool),
            infos,
        )

    def _infos(self, extra: dict, mask: np.ndarray | None = None) -> dict[str, Any]:
        mask = np.ones(self.num_envs, bool) if mask is None else mask
        rewards = {k: np.asarray(v) for k, v in extra["rewards"].items()}
        infos = {
            "speed": np.asarray(extra["speed"]),
            "crashed": np.asarray(extra["crashed"]),
            "rewards": {**rewards, **{f"_{k}": mask for k in rewards}},
        }
        infos.update({"_speed": mask, "_crashed": mask, "_rewards": mask})
        return infos
