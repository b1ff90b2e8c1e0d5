"""What the algorithms' configs share: the env and run options and the env they build."""

import dataclasses
from typing import Any, Literal

import jax
import jax.numpy as jnp

import jaxhighway
from jaxhighway.behaviors import CLASS_NAMES, CLASS_PATHS, class_id
from jaxhighway.observation_config import GRAYSCALE_EXAMPLE

# jaxhighway's env ids (`jaxhighway.ENV_IDS`), spelt out for the command-line parser;
# tests/test_ippo.py checks that they stay equal.
EnvId = Literal[
    "highway-v0", "highway-fast-v0", "merge-v0", "merge-v1", "merge-generic-v0",
    "merge-generic-v1", "roundabout-v0", "roundabout-v1", "roundabout-generic-v0",
    "roundabout-generic-v1", "exit-v0", "exit-v1", "two-way-v0", "u-turn-v0", "u-turn-v1",
]  # fmt: skip


# Traffic models of `RunConfig.traffic`: highway-env's behaviour classes and their mixture.
TRAFFIC_MODELS = Literal[
    "IDMVehicle", "LinearVehicle", "AggressiveVehicle", "DefensiveVehicle", "mixture"
]  # fmt: skip


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Env and run options shared by `ippo.Config` and `dqn.Config`. A subclass provides
    `resolved_env_id`, `num_agents` and `num_vehicles` (uncontrolled vehicles)."""

    # ENV
    lanes_count: int | None = None
    """Number of lanes (None: the env id's default, 4 for highway-v0, 3 for -fast-v0)."""
    duration: int | None = None
    """Episode time limit [s] (None: the env id's default, 40 for highway-v0, 30 for -fast)."""
    multi_agent_termination: Literal["agent_0", "any", "all"] = "agent_0"
    """When the episode ends: agent 0 crashed (highway-env), any or all agents crashed."""
    observation: Literal[
        "default", "TimeToCollision", "OccupancyGrid", "LidarObservation", "GrayscaleObservation"
    ] = "default"
    """Each agent's observation: the env id's own (Kinematics), or highway-env's
    TimeToCollision grid (3 x 3 x 10 at 1 Hz), LidarObservation (16 cells), OccupancyGrid
    (its default features on an 11 x 11 grid; highway ids only), with highway-env's
    default options, or GrayscaleObservation (4 stacked 128 x 64 frames at 1.75 px/m,
    highway-env's example); the MLPs flatten them (the DQN's network='cnn' /
    'nature_cnn' convolve the grids / frames)."""
    action: Literal["DiscreteMetaAction", "DiscreteAction", "ContinuousAction"] = (
        "DiscreteMetaAction"
    )
    """Each agent's action type: highway-env's meta-actions (lane changes, faster,
    slower), DiscreteAction's grid of `actions_per_axis`^2 (acceleration, steering)
    commands, or ContinuousAction's (acceleration, steering) in [-1, 1]^2 (the PPO
    learners only; highway ids only for the last two)."""
    actions_per_axis: int = 5
    """DiscreteAction's grid size per axis (5: 25 actions over [-5, 5] m/s2 x
    [-pi/4, pi/4] rad)."""
    traffic: TRAFFIC_MODELS = "IDMVehicle"
    """The traffic's behaviour model (`jaxhighway.behaviors`; highway ids only for all
    but IDMVehicle): one of highway-env's classes, or "mixture" (the four in equal
    fractions, as params: `other_vehicles_mixture`)."""

    # RUN
    seed: int = 0
    """Base seed; seed i of `num_seeds` uses split(key(seed), num_seeds)[i]."""
    num_seeds: int = 1
    """Independent training runs, vmapped together."""


def env_config(config: Any) -> dict[str, Any]:
    """The highway-env config dict of an algorithm config (always multi-agent: obs and
    action have an agent axis, of size 1 with one controlled vehicle)."""
    cfg: dict[str, Any] = {
        **jaxhighway.multi_agent_config(
            config.num_agents, vehicles_count(config), config.resolved_env_id
        ),
        "multi_agent_termination": config.multi_agent_termination,
    }
    if config.observation != "default":
        inner = {"type": config.observation}
        if config.observation == "GrayscaleObservation":
            inner = dict(GRAYSCALE_EXAMPLE)
        cfg["observation"] = {"type": "MultiAgentObservation", "observation_config": inner}
    if config.action == "DiscreteAction":
        cfg["action"] = {"type": "MultiAgentAction", "action_config": {
            "type": "DiscreteAction", "actions_per_axis": config.actions_per_axis}}  # fmt: skip
    elif config.action == "ContinuousAction":
        cfg["action"] = {"type": "MultiAgentAction",
                         "action_config": {"type": "ContinuousAction"}}  # fmt: skip
    if config.traffic == "mixture":
        cfg["other_vehicles_mixture"] = {name: 1.0 for name in CLASS_NAMES}
    elif config.traffic != "IDMVehicle":
        cfg["other_vehicles_type"] = CLASS_PATHS[class_id(config.traffic)]
    if config.lanes_count is not None:
        cfg["lanes_count"] = config.lanes_count
    if config.duration is not None:
        cfg["duration"] = config.duration
    return cfg


def vehicles_count(config: Any) -> int | None:
    """The traffic count to configure: the config's, 10 by default where the scenario
    has the key (the 3 + 10 highway setup), None where it has not (merge-v0)."""
    from jaxhighway.scenarios import scenario_of

    env_id = config.resolved_env_id
    if "vehicles_count" not in scenario_of(env_id).default_config(env_id):
        if config.num_vehicles is not None:
            raise ValueError(f"{env_id} has no vehicles_count (its traffic is fixed)")
        return None
    return 10 if config.num_vehicles is None else config.num_vehicles


def make_env(config: Any) -> tuple[jaxhighway.HighwayEnv, jaxhighway.EnvParams]:
    """`jaxhighway.make` for an algorithm config."""
    return jaxhighway.make(config.resolved_env_id, config=env_config(config))


def network_for(algo: Any, config: Any, env: jaxhighway.Env):
    """`algo.make_network` sized for `env`: its discrete actions, or ContinuousAction's
    vector (a Gaussian policy: the PPO learners only), on its observation's rank."""
    c = env.env_config
    obs_ndim = len(c.single_observation_shape)
    if c.action_type == "ContinuousAction":
        return algo.make_network(config, c.action_size, obs_ndim, continuous=True)
    return algo.make_network(config, c.num_actions, obs_ndim)


def track_episodes(
    rs: Any,
    reward: jax.Array,
    crashed: jax.Array,
    terminated: jax.Array,
    done: jax.Array,
    speed: jax.Array,
) -> tuple[dict[str, jax.Array], dict[str, jax.Array]]:
    """The per-agent episode bookkeeping of one batched env step, shared by the learners.

    Args:
        rs: a runner state with `alive` (not yet terminated in this episode), `ep_return`,
            `ep_crashed` (num_envs, num_agents) and `ep_length` (num_envs,), before the step.
        reward, crashed, terminated, speed: (num_envs, num_agents) of the step.
        done: (num_envs,) the episode ended at this step (the env auto-reset).

    Returns:
        (`episode_sums` of the step, counted over the steps each agent was alive; the
        runner state's `alive`, `ep_return`, `ep_crashed`, `ep_length` after it, reset
        where the episode ended).
    """
    valid = rs.alive
    ep_return = rs.ep_return + reward * valid
    ep_crashed = rs.ep_crashed | (crashed & valid)
    ep_length = rs.ep_length + 1
    done_a = jnp.broadcast_to(done[:, None], valid.shape)
    stats = episode_sums(done, ep_return, ep_crashed, ep_length, valid, speed)
    return stats, {
        "alive": jnp.where(done_a, True, rs.alive & ~terminated),
        "ep_return": jnp.where(done_a, 0.0, ep_return),
        "ep_crashed": jnp.where(done_a, False, ep_crashed),
        "ep_length": jnp.where(done, 0, ep_length),
    }


def episode_sums(
    done: jax.Array,
    ep_return: jax.Array,
    ep_crashed: jax.Array,
    ep_length: jax.Array,
    valid: jax.Array,
    speed: jax.Array,
) -> dict[str, jax.Array]:
    """The training statistics of one batched env step, as sums over its envs and agents.

    Args:
        done: (num_envs,) the episode ended at this step.
        ep_return, ep_crashed: (num_envs, num_agents) per-agent return and crash so far,
            this step included.
        ep_length: (num_envs,) episode length so far [steps], this step included.
        valid: (num_envs, num_agents) the agent had not terminated before this step.
        speed: (num_envs, num_agents) [m/s].

    Returns:
        Scalars: finished "episodes", and their "return_sum", "crash_sum" (agent-episodes
        with a crash) and "length_sum"; "speed_sum" and "valid_sum" over valid agents.
    """
    done_a = jnp.broadcast_to(done[:, None], valid.shape)
    return {
        "episodes": jnp.sum(done),
        "return_sum": jnp.sum(jnp.where(done_a, ep_return, 0.0)),
        "crash_sum": jnp.sum(done_a & ep_crashed),
        "length_sum": jnp.sum(jnp.where(done, ep_length, 0)),
        "speed_sum": jnp.sum(jnp.where(valid, speed, 0.0)),
        "valid_sum": jnp.sum(valid),
    }
