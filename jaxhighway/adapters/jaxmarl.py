"""JaxMARL `MultiAgentEnv` over jaxhighway: K controlled vehicles as agents "agent_0" ...

    env = JaxMARLHighway("highway-v0", jaxhighway.multi_agent_config(3, 10))
    obs, state = env.reset(key)                          # obs: {"agent_0": (V*F,), ...}
    obs, state, rewards, dones, infos = env.step(key, state, actions)

Written so that JaxMARL's baselines (`baselines/IPPO/ippo_ff_mpe.py`,
`baselines/MAPPO/mappo_rnn_mpe.py`, the Q-learning ones through `CTRolloutManager`) and
its wrappers (`jaxmarl.wrappers.baselines`) run with only the env line changed:

- With jaxmarl installed the class subclasses `jaxmarl.environments.multi_agent_env.
  MultiAgentEnv` and its spaces are jaxmarl's `Box`/`Discrete` (`CTRolloutManager` checks
  them with isinstance). Without it, a stand-in base with the same `step` and the spaces of
  `jaxhighway.adapters.spaces` keep the same API. (Importing jaxmarl 0.2.0 takes ~8 s on
  CPU: its package imports every env; `jaxhighway.adapters` defers it to first use.)
- `step` is `MultiAgentEnv.step`: it calls `step_env` and auto-resets when
  `dones["__all__"]` (to `reset_state` if given, else `reset` of a split key), with the
  same key split as `HighwayEnv.step_auto_reset`, so both give equal results.
- Observations are flat per agent, `(V * F,)` (JaxMARL's scripts size their networks from
  `observation_space(agent).shape` and feed flat vectors); `flatten_obs=False` keeps
  highway-env's `(V, F)`.
- Actions: DiscreteMetaAction ids per agent, shape `()` or `(1,)` (both seen in JaxMARL's
  scripts), ints or integral floats; other values act as IDLE, as in `HighwayEnv`.
- `dones[agent]` is the agent's terminated | truncated (sticky after a crash: a crashed
  vehicle stays on the road, stopped, until the episode ends); `dones["__all__"]` is the
  episode's end (see `multi_agent_termination`).
- Every `infos` leaf has shape `(K,)`, one value per agent, because the scripts reshape
  every entry to `(NUM_ACTORS,)`. Hence no `"final_observation"` by default (JaxMARL's
  own envs give none either); `final_observation=True` adds it, `(K, *obs_shape)`.
- World state for MAPPO: `get_world_state(state)` is what MAPPO's `MPEWorldStateWrapper`
  builds, every agent's flat observation concatenated, the same row for each agent,
  `(K, K * V * F)`; `world_state_size()` is its length.
"""

import io
import math
import sys
from functools import partial

import jax
import jax.numpy as jnp
from jax import Array

import jaxhighway
from jaxhighway.adapters._common import as_multi_agent, discrete_actions_only
from jaxhighway.params import EnvParams
from jaxhighway.types import EnvState


def _import_jaxmarl_quietly() -> tuple[type, type, type]:
    """jaxmarl's (MultiAgentEnv, Box, Discrete), leaving sys.stdout and sys.stderr as they
    were: jaxmarl 0.2.0's mabrax module resets both to sys.__stdout__/__stderr__ on import
    (undoing pytest's capture or a caller's redirection), and its env package prints two
    lines about submoduled envs, which the swapped sink swallows."""
    saved = sys.stdout, sys.stderr, sys.__stdout__
    sys.stdout = sys.__stdout__ = io.StringIO()
    try:
        from jaxmarl.environments.multi_agent_env import MultiAgentEnv
        from jaxmarl.environments.spaces import Box, Discrete
    finally:
        sys.stdout, sys.stderr, sys.__stdout__ = saved
    return MultiAgentEnv, Box, Discrete


try:
    MultiAgentEnv, Box, Discrete = _import_jaxmarl_quietly()
    HAS_JAXMARL = True
except ImportError:
    HAS_JAXMARL = False
    from jaxhighway.adapters.spaces import Box, Discrete

    class MultiAgentEnv:
        """Stand-in for jaxmarl's `MultiAgentEnv` (0.2.0) when jaxmarl is not installed:
        the same attributes and the same auto-resetting `step`."""

        def __init__(self, num_agents: int):
            self.num_agents = num_agents
            self.agents = [f"agent_{i}" for i in range(num_agents)]
            self.observation_spaces = {}
            self.action_spaces = {}

        @partial(jax.jit, static_argnums=(0,))
        def step(self, key, state, actions, reset_state=None):
            """`step_env`, then the reset state and obs where `dones["__all__"]`."""
            key, key_reset = jax.random.split(key)
            obs_st, state_st, rewards, dones, infos = self.step_env(key, state, actions)
            if reset_state is None:
                obs_re, state_re = self.reset(key_reset)
            else:
                obs_re, state_re = self.get_obs(reset_state), reset_state
            done = dones["__all__"]
            state = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), state_re, state_st)
            obs = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), obs_re, obs_st)
            return obs, state, rewards, dones, infos

        def observation_space(self, agent: str):
            return self.observation_spaces[agent]

        def action_space(self, agent: str):
            return self.action_spaces[agent]

        @property
        def name(self) -> str:
            return type(self).__name__


class JaxMARLHighway(MultiAgentEnv):
    """K controlled vehicles as JaxMARL agents (see the module docstring).

    Args:
        env_id: "highway-v0" or "highway-fast-v0".
        config: highway-env config dict; a single-agent one is wrapped in MultiAgent types.
        params: optional `EnvParams` replacing the config's (e.g. a changed duration).
        flatten_obs: observations `(V * F,)` per agent (default, as JaxMARL's MPE envs), or
            highway-env's `(V, F)` if False.
        final_observation: add `infos["final_observation"]`, `(K, *obs_shape)`, the
            pre-reset observation (off by default: JaxMARL's scripts reshape every info leaf
            to one value per agent, and JaxMARL's envs give none).
    """

    def __init__(
        self,
        env_id: str = "highway-v0",
        config: dict | None = None,
        params: EnvParams | None = None,
        flatten_obs: bool = True,
        final_observation: bool = False,
    ):
        env, default_params = jaxhighway.make(env_id, as_multi_agent(config))
        discrete_actions_only(env, "JaxMARL")
        super().__init__(num_agents=env.num_agents)
        self.env = env
        self.env_id = env_id
        self.params = default_params if params is None else params
        self.config = env.config
        self.flatten_obs = flatten_obs
        self.final_observation = final_observation
        c = env.env_config
        single = c.single_observation_shape
        self.obs_shape = (math.prod(single),) if flatten_obs else single
        self.num_actions = env.num_actions
        # highway-env's bounds (its Kinematics Box is unbounded: normalised features may
        # exceed 1).
        low, high = c.observation_bounds
        dtype = jnp.dtype(c.observation_dtype)
        self.observation_spaces = {a: Box(low, high, self.obs_shape, dtype)
                                   for a in self.agents}  # fmt: skip
        self.action_spaces = {a: Discrete(self.num_actions) for a in self.agents}

    # ------------------------------------------------------------------ metadata
    @property
    def name(self) -> str:
        """The env id, e.g. "highway-v0" (CTRolloutManager matches names like "smax")."""
        return self.env_id

    @property
    def agent_classes(self) -> dict[str, list[str]]:
        """One class: every controlled vehicle is the same MDPVehicle (MPE's default)."""
        return {"agents": list(self.agents)}

    # ------------------------------------------------------------------ dict <-> array
    def _split(self, x: Array) -> dict[str, Array]:
        """(K, ...) -> {agent: (...)}."""
        return {a: x[i] for i, a in enumerate(self.agents)}

    def _stack_actions(self, actions: dict[str, Array]) -> Array:
        """{agent: () or (1,)} -> (K,), in the given dtype: the env treats a non-integral
        or out-of-range value as IDLE (never a truncated id)."""
        return jnp.stack([jnp.reshape(jnp.asarray(actions[a]), ()) for a in self.agents])

    def _shape_obs(self, obs: Array) -> Array:
        """(K, *observation shape) -> (K, *obs_shape)."""
        return obs.reshape((self.num_agents, *self.obs_shape))

    # ------------------------------------------------------------------ MultiAgentEnv API
    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: Array) -> tuple[dict[str, Array], EnvState]:
        """New episode: ({agent: obs_shape}, state)."""
        obs, state = self.env.reset_env(key, self.params)
        return self._split(self._shape_obs(obs)), state

    def step_env(self, key: Array, state: EnvState, actions: dict[str, Array]):
        """One step without auto-reset (`MultiAgentEnv.step` adds it).

        Returns:
            obs {agent: obs_shape}, state, rewards {agent: ()}, dones {agent: (),
            "__all__": ()}, infos {name: (K,) or nested dicts of (K,)}.
        """
        obs, state, reward, terminated, truncated, info = self.env.step_env(
            key, state, self._stack_actions(actions), self.params
        )
        obs = self._shape_obs(obs)
        done = info["done"]
        info = {**info, "terminated": terminated, "truncated": truncated}
        k = self.num_agents
        # Scalars (episode-wide values) get the agent axis: the scripts reshape per actor.
        info = jax.tree.map(lambda x: jnp.broadcast_to(x, (k,)) if x.ndim == 0 else x, info)
        if self.final_observation:
            info["final_observation"] = obs
        dones = self._split(terminated | truncated)
        dones["__all__"] = done
        return self._split(obs), state, self._split(reward), dones, info

    def get_obs(self, state: EnvState) -> dict[str, Array]:
        """{agent: obs_shape} of `state` (used by `step` with `reset_state`)."""
        return self._split(self._shape_obs(self.env.observe(state, self.params)))

    def get_avail_actions(self, state: EnvState) -> dict[str, Array]:
        """{agent: (num_actions,) bool}, all True: DiscreteMetaAction allows every action
        always (highway-env ignores a lane change off the road and a speed change past the
        target-speed range)."""
        del state
        return {a: jnp.ones((self.num_actions,), bool) for a in self.agents}

    # ------------------------------------------------------------------ MAPPO world state
    def get_world_state(self, state: EnvState) -> Array:
        """(K, K * D): all agents' flat observations (D values each) concatenated in agent
        order, the same row for every agent, as MAPPO's `MPEWorldStateWrapper` builds it."""
        flat = self.env.observe(state, self.params).reshape(-1)
        return jnp.broadcast_to(flat, (self.num_agents, flat.shape[0]))

    def world_state_size(self) -> int:
        """Length of a world-state row (a method, as in JaxMARL's MAPPO wrappers)."""
        c = self.env.env_config
        return self.num_agents * math.prod(c.single_observation_shape)
