"""Helpers shared by the adapters: jitted per-env functions, multi-agent configs."""

import copy
import functools
from typing import Any

import jax

from jaxhighway.straight_road_env import HighwayEnv
from jaxhighway.utils import compiler_options

IDLE = 1  # DiscreteMetaAction id of IDLE


@functools.cache
def jitted(env: HighwayEnv) -> tuple:
    """(reset_env, step_env) of `env`, jitted once per equal env config (no auto-reset)."""
    opts = compiler_options()
    return (
        jax.jit(env.reset_env, compiler_options=opts),
        jax.jit(env.step_env, compiler_options=opts),
    )


def as_multi_agent(config: dict[str, Any] | None) -> dict[str, Any]:
    """`config` with its action and observation wrapped in MultiAgentAction/Observation
    (unchanged when they already are): the form the multi-agent adapters need."""
    config = copy.deepcopy(dict(config or {}))
    act = config.get("action", {"type": "DiscreteMetaAction"})
    if act.get("type") != "MultiAgentAction":
        config["action"] = {"type": "MultiAgentAction", "action_config": act}
    obs = config.get("observation", {"type": "Kinematics"})
    if obs.get("type") != "MultiAgentObservation":
        config["observation"] = {"type": "MultiAgentObservation", "observation_config": obs}
    return config


def discrete_actions_only(env: Any, adapter: str) -> None:
    """Raise NotImplementedError for a ContinuousAction env in an adapter of discrete
    action spaces only."""
    if env.env_config.action_type == "ContinuousAction":
        raise NotImplementedError(
            f"the {adapter} adapter takes discrete actions (DiscreteMetaAction, "
            "DiscreteAction) so far; use the Gymnasium or gymnax adapter, or the env "
            "itself, for ContinuousAction"
        )


def agent_names(num_agents: int) -> list[str]:
    return [f"agent_{i}" for i in range(num_agents)]
