"""Driving metrics of highway-env episodes, recorded from highway-env's own states the way
`jaxhighway.metrics.rollout` records jaxhighway's (`jaxhighway.metrics.record_step` on
`parity.state_translate` states), so both simulators' metrics compare one for one."""

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxhighway.metrics import DrivingRecord, record_step
from parity.state_translate import vehicles_from_highway_env


def record_highway_env_episode(
    hw_env: Any, act: Callable[[int, Any], Any], num_steps: int
) -> tuple[DrivingRecord, np.ndarray]:
    """Step a reset highway-env env with `act(t, obs) -> action` until its episode ends
    (or `num_steps`), recording each step.

    Returns:
        (DrivingRecord (num_steps, num_agents): steps after the end are invalid,
        per-agent return (num_agents,)).
    """
    u = hw_env.unwrapped
    controlled = jnp.asarray([u.road.vehicles.index(v) for v in u.controlled_vehicles])
    num_agents = controlled.shape[0]
    period = 1 / u.config["policy_frequency"]
    obs = u.observation_type.observe()
    alive, running = np.ones(num_agents, bool), True
    rows, ret = [], np.zeros(num_agents)
    before = vehicles_from_highway_env(hw_env)
    for t in range(num_steps):
        if not running:
            rows.append(rows[-1].replace(valid=jnp.zeros(num_agents, bool)))
            continue
        obs, reward, terminated, truncated, info = hw_env.step(act(t, obs))
        after = vehicles_from_highway_env(hw_env)
        rewards = np.asarray(info.get("agents_rewards", reward), float).reshape(-1)
        done = bool(terminated or truncated)
        on_road = [v.on_road for v in u.controlled_vehicles]
        step_info = {"on_road": jnp.asarray(on_road), "done": jnp.asarray(done)}
        valid = jnp.asarray(alive & running)
        rows.append(record_step(before, after, controlled, step_info, valid, period))
        ret += np.where(alive, np.broadcast_to(rewards, (num_agents,)), 0.0)
        alive &= ~np.array([v.crashed for v in u.controlled_vehicles])
        running = not done
        before = after
    return jax.tree.map(lambda *xs: jnp.stack(xs), *rows), ret
