"""MAPPO: PPO with shared-parameter actors and a centralised critic, for multi-agent
jaxhighway. Everything but the critic's input is IPPO's (`algos.ippo`: the rollout, GAE
with truncation bootstrap, the losses, the masks of terminated agents).

Origin: Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative Multi-Agent
Games" (MAPPO), and JaxMARL's `baselines/MAPPO` (Rutherford et al. 2023).

The critic's global state. Each agent's value is V(s, a) of an *agent-specific* global
state: the observations of every controlled vehicle of the env, in agent order, followed
by the agent's one-hot id (MAPPO's "EP + agent id" variant). Why this one:
- it is built from what the env already returns, so the truncation bootstrap works
  unchanged: `info["final_observation"]` gives the global state after an auto-reset;
- it holds every controlled vehicle's neighbourhood (up to `obs_vehicles` vehicles around
  each), which is what their joint outcome depends on, in the normalised, ego-relative
  features the actors already see; an absolute Kinematics of the whole road would need
  a second observation per step and a scale per road;
- the id lets one critic give each agent its own value (their rewards differ).
The actor still sees its own observation only (decentralised execution), so evaluation,
checkpoints and `greedy_action` are IPPO's.
"""

import dataclasses
import sys

import jax
import jax.numpy as jnp

from algos import ippo
from algos.ippo import ActorCritic, env_config, greedy_action, make_env  # noqa: F401

NAME = "mappo"


@dataclasses.dataclass(frozen=True)
class Config(ippo.Config):
    """MAPPO on multi-agent highway: K controlled vehicles share one actor; the critic
    sees every controlled vehicle's observation."""


def critic_input(obs: jax.Array) -> jax.Array:
    """Agent-specific global states from the agents' observations.

    Args:
        obs: (num_envs, num_agents, *observation shape).

    Returns:
        (num_envs, num_agents, num_agents * prod(observation shape) + num_agents): row a
        holds every agent's flattened observation (agent 0 first), then one_hot(a).
    """
    num_envs, num_agents = obs.shape[:2]
    joint = obs.reshape((num_envs, 1, -1)).astype(jnp.float32)
    joint = jnp.broadcast_to(joint, (num_envs, num_agents, joint.shape[-1]))
    agent_id = jnp.eye(num_agents, dtype=jnp.float32)
    agent_id = jnp.broadcast_to(agent_id, (num_envs, num_agents, num_agents))
    return jnp.concatenate([joint, agent_id], axis=-1)


def make_network(config: Config, num_actions: int, obs_ndim: int = 2) -> ActorCritic:
    return ActorCritic(
        num_actions, tuple(config.hidden_sizes), config.activation, obs_ndim, critic_ndim=1
    )


def init_inputs(env) -> tuple[jax.Array, jax.Array]:
    """Example inputs of `network.init` for one actor: (observation, global state)."""
    (obs,) = ippo.init_inputs(env)
    state = critic_input(jnp.zeros((1, env.num_agents, *obs.shape[1:])))[:, 0]
    return obs, state


# IPPO's `init`, `rollout` and `update_step` with the centralised critic; `make_train(config)(rng)`.
make_train_fns, make_train = ippo.setting_functions(__name__)

if __name__ == "__main__":
    ippo.main(sys.modules[__name__])
