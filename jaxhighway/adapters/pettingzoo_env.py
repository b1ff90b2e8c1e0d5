"""PettingZoo `ParallelEnv` over a multi-agent jaxhighway env. Needs pettingzoo.

Agents "agent_0" ... "agent_{K-1}" are the K controlled vehicles (a single-agent config is
wrapped in MultiAgentAction/MultiAgentObservation). Per agent: observation
`Box(-inf, inf, (V, F), float32)`, action `Discrete(5)`, jaxhighway's per-agent reward.

Termination: an agent is terminated when its vehicle crashes (or leaves the road with
`offroad_terminal`) and is then removed from `agents`; its vehicle stays on the road,
crashed, until the episode ends. The episode ends as `multi_agent_termination` says
("agent_0": when agent 0 terminates, as highway-env; "any"; "all") or at the time limit:
every remaining agent is then terminated (own crash) or truncated, and `agents` is empty.
Call `reset()` to start the next episode (no auto-reset).
"""

import copy

import jax
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

import jaxhighway
from jaxhighway.adapters._common import (
    IDLE,
    agent_names,
    as_multi_agent,
    discrete_actions_only,
    jitted,
)
from jaxhighway.adapters.gymnasium_env import _check_actions, _key_from, _no_render, single_spaces


class JaxHighwayParallelEnv(ParallelEnv):
    """PettingZoo Parallel API for K controlled vehicles (see the module docstring).

    Args:
        env_id: "highway-v0" or "highway-fast-v0".
        config: highway-env config dict (e.g. `jaxhighway.multi_agent_config(3, 10)`).
        render_mode: must be None.
    """

    metadata = {"name": "jaxhighway_highway_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self, env_id: str = "highway-v0", config: dict | None = None, render_mode: str | None = None
    ):
        _no_render(render_mode)
        self.render_mode = None
        self.metadata = {**self.metadata, "name": f"jaxhighway_{env_id.replace('-', '_')}"}
        self.jax_env, self.params = jaxhighway.make(env_id, as_multi_agent(config))
        discrete_actions_only(self.jax_env, "PettingZoo")
        self.config = self.jax_env.config
        self.possible_agents = agent_names(self.jax_env.num_agents)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        obs_space, act_space = single_spaces(self.jax_env)
        # One space object per agent, returned as is by observation_space/action_space.
        self._obs_spaces = {a: copy.deepcopy(obs_space) for a in self.possible_agents}
        self._act_spaces = {a: copy.deepcopy(act_space) for a in self.possible_agents}
        self._reset_fn, self._step_fn = jitted(self.jax_env)
        self._key: jax.Array | None = None
        self._np_random = np.random.default_rng()
        self._state = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._key = jax.random.key(seed)
            self._np_random = np.random.default_rng(seed)
        elif self._key is None:
            self._key = _key_from(self._np_random)
        self._key, key = jax.random.split(self._key)
        obs, self._state = self._reset_fn(key, self.params)
        obs = np.asarray(obs, self.jax_env.env_config.observation_dtype)
        self.agents = list(self.possible_agents)
        return {a: obs[i] for i, a in enumerate(self.agents)}, {a: {} for a in self.agents}

    def step(self, actions: dict):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        live = list(self.agents)
        a = np.full(self.jax_env.num_agents, IDLE, np.int32)  # removed agents idle
        for agent, act in actions.items():
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r}; agents: {self.possible_agents}")
            if agent in live:
                try:
                    a[self._index[agent]] = _check_actions(act, (), self.jax_env)
                except ValueError as e:
                    raise ValueError(f"{agent}: {e}") from None
        obs, self._state, reward, terminated, truncated, info = self._step_fn(
            self._key, self._state, a, self.params
        )
        obs, reward, terminated, truncated, info = jax.device_get(
            (obs, reward, terminated, truncated, info)
        )
        obs = np.asarray(obs, self.jax_env.env_config.observation_dtype)
        ids = [self._index[agent] for agent in live]
        infos = {
            agent: {
                "speed": float(info["speed"][i]),
                "crashed": bool(info["crashed"][i]),
                "on_road": bool(info["on_road"][i]),
                "rewards": {k: float(v[i]) for k, v in info["rewards"].items()},
            }
            for agent, i in zip(live, ids, strict=True)
        }
        term = {agent: bool(terminated[i]) for agent, i in zip(live, ids, strict=True)}
        trunc = {agent: bool(truncated[i]) for agent, i in zip(live, ids, strict=True)}
        if bool(info["done"]):
            self.agents = []
        else:
            self.agents = [agent for agent in live if not (term[agent] or trunc[agent])]
        return (
            {agent: obs[i] for agent, i in zip(live, ids, strict=True)},
            {agent: float(reward[i]) for agent, i in zip(live, ids, strict=True)},
            term,
            trunc,
            infos,
        )

    def close(self) -> None:
        pass
