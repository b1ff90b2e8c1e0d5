"""JaxMARL-shaped functional multi-agent env: dicts keyed by agent, `dones["__all__"]`.

    env = JaxMARLHighway("highway-v0", jaxhighway.multi_agent_config(3, 10))
    obs, state = env.reset(key)                        # obs: {"agent_0": (V, F), ...}
    obs, state, rewards, dones, infos = env.step(key, state, actions)

`reset` and `step` are pure and jitted (`self` static, hashed by identity), so they can be
called inside the caller's own `jit`/`vmap`/`scan`, as JaxMARL's `MultiAgentEnv`. `step`
auto-resets when `dones["__all__"]` (the episode's end, see `multi_agent_termination`);
`dones[agent]` is the agent's terminated | truncated (sticky after a crash: a crashed
vehicle stays on the road, stopped, until the episode ends). `infos` holds arrays with a
leading agent axis (K, ...), including "terminated", "truncated" and "final_observation".
"""

from functools import partial

import jax
import jax.numpy as jnp
from jax import Array

import jaxhighway
from jaxhighway.adapters._common import agent_names, as_multi_agent
from jaxhighway.adapters.spaces import Box, Discrete
from jaxhighway.params import EnvParams
from jaxhighway.types import EnvState


class JaxMARLHighway:
    """K controlled vehicles as JaxMARL agents "agent_0" ... (see the module docstring).

    Args:
        env_id: "highway-v0" or "highway-fast-v0".
        config: highway-env config dict; a single-agent one is wrapped in MultiAgent types.
        params: optional `EnvParams` replacing the config's (e.g. a changed duration).
    """

    def __init__(
        self,
        env_id: str = "highway-v0",
        config: dict | None = None,
        params: EnvParams | None = None,
    ):
        self.env, default_params = jaxhighway.make(env_id, as_multi_agent(config))
        self.params = default_params if params is None else params
        self.config = self.env.config
        self.num_agents = self.env.num_agents
        self.agents = agent_names(self.num_agents)
        c = self.env.env_config
        obs_shape = (c.obs_vehicles_count, len(c.obs_features))
        self.observation_spaces = {
            a: Box(-jnp.inf, jnp.inf, obs_shape, jnp.float32) for a in self.agents
        }
        self.action_spaces = {a: Discrete(self.env.num_actions) for a in self.agents}

    def observation_space(self, agent: str) -> Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> Discrete:
        return self.action_spaces[agent]

    def _dict(self, x: Array) -> dict[str, Array]:
        return {a: x[i] for i, a in enumerate(self.agents)}

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: Array) -> tuple[dict[str, Array], EnvState]:
        obs, state = self.env.reset_env(key, self.params)
        return self._dict(obs), state

    @partial(jax.jit, static_argnums=(0,))
    def step(
        self,
        key: Array,
        state: EnvState,
        actions: dict[str, Array],
        reset_state: EnvState | None = None,
    ):
        """One step with auto-reset (to `reset_state` if given, else a fresh episode)."""
        action = jnp.stack([jnp.asarray(actions[a], jnp.int32) for a in self.agents])
        key_step, key_reset = jax.random.split(key)
        obs_st, state_st, reward, terminated, truncated, info = self.env.step_env(
            key_step, state, action, self.params
        )
        if reset_state is None:
            obs_re, state_re = self.env.reset_env(key_reset, self.params)
        else:
            obs_re, state_re = self.env.observe(reset_state), reset_state
        done = info["done"]
        state = jax.tree.map(lambda r, s: jnp.where(done, r, s), state_re, state_st)
        obs = jnp.where(done, obs_re, obs_st)
        k = self.num_agents
        info = {**info, "terminated": terminated, "truncated": truncated}
        info["final_observation"] = obs_st
        # Every info leaf gets the leading agent axis (JaxMARL loops reshape them per actor).
        info = jax.tree.map(lambda x: jnp.broadcast_to(x, (k,)) if x.ndim == 0 else x, info)
        dones = self._dict(terminated | truncated)
        dones["__all__"] = done
        return self._dict(obs), state, self._dict(reward), dones, info
