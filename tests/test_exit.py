"""exit-v0 / exit-v1: the road, lock-step with highway-env (single- and multi-agent), the
seeded reset, ExitObservation, success and reward, config."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import seeded_reset_against_highway_env, slow_except

import jaxhighway
from jaxhighway.scenarios.exit import make_road
from parity.lockstep import run_episode


def _highway_env(env_id="exit-v0", config=None):
    import gymnasium as gym
    import highway_env  # noqa: F401

    return gym.make(env_id, config=config or {})


def test_road_is_highway_envs():
    hw = _highway_env().unwrapped
    hw.reset(seed=0)
    net = make_road(6)
    names = [(f, t, i) for f, tos in hw.road.network.graph.items() for t, lanes in tos.items()
             for i in range(len(lanes))]  # fmt: skip
    assert list(net.spec().names) == names and len(names) == 20
    for (f, t, i), (_, ours) in zip(names, net.lanes(), strict=True):
        theirs = hw.road.network.get_lane((f, t, i))
        assert (ours.length, ours.speed_limit, ours.forbidden) == (
            theirs.length, theirs.speed_limit, theirs.forbidden,
        )  # fmt: skip
        for s in (0.0, 50.0, ours.length):
            np.testing.assert_array_equal(ours.position(s, 1.5), theirs.position(s, 1.5))


@pytest.mark.parametrize(
    ("env_id", "config", "policy", "seeds"),
    slow_except(
        [
            ("exit-v0", {}, "random", range(1)),
            ("exit-v1", {}, "lanes", range(1)),
            ("exit-v0", jaxhighway.multi_agent_config(3, None, "exit-v0"), "random", range(1)),
        ],
        {2},
    ),
)
def test_lockstep_with_highway_env(x64, env_id, config, policy, seeds):
    """Every vehicle (routes included), observation, reward and termination at every
    step, full episodes; highway-env itself drives several controlled vehicles here."""
    for seed in seeds:
        r = run_episode(env_id, config, seed, policy)
        assert r.first_divergence is None, (seed, r.mismatches)
        assert r.first_over_tolerance is None, (seed, r.mismatches)


@pytest.mark.parametrize(
    "config",
    [
        # the default config: python -m parity.reset_equality
        {"lanes_count": 4, "vehicles_count": 7, "controlled_vehicles": 2},
        # a BicycleVehicle ego has no route (and its lateral speed and yaw rate)
        {"vehicles_count": 7, "action": {"type": "ContinuousAction", "dynamical": True}},
    ],
)
def test_reset_from_highway_seed_is_highway_envs_reset(x64, config):
    # more seeds: python -m parity.reset_equality
    seeded_reset_against_highway_env(_highway_env(config=config), 0, atol=0.0, obs_atol=0.0)


def test_exit_observation_x_is_the_distance_along_the_exit_lane():
    env, params = jaxhighway.make("exit-v0", {"observation": {
        "type": "ExitObservation", "normalize": False, "features": ["presence", "x", "y"],
    }})  # fmt: skip
    obs, state = env.reset(jax.random.key(0), params)
    x = float(state.vehicles.position[0, 0])
    np.testing.assert_allclose(obs[0], [1, x - 400, 0], rtol=1e-6)
    # The others stay relative to the ego's position, not to its exit-lane coordinate.
    np.testing.assert_allclose(obs[1, 1], float(state.vehicles.position[1, 0]) - x, rtol=1e-5)


def test_success_when_the_ego_targets_the_exit_lane():
    env, params = jaxhighway.make("exit-v0", {"lanes_count": 2, "vehicles_count": 1})
    obs, state = env.reset(jax.random.key(0), params)
    exit_lane = env.spec.lane_id(("1", "2", 2))
    v = state.vehicles
    lane = env.spec.lane_id(("1", "2", 1))
    v = v.replace(
        position=v.position.at[0].set(jnp.asarray([420.0, 4.0], v.position.dtype)),
        lane_index=v.lane_index.at[0].set(lane),
        target_lane_index=v.target_lane_index.at[0].set(lane),
    )
    state = state.replace(vehicles=v)
    _, state, reward, terminated, truncated, info = env.step(jax.random.key(1), state, 2, params)
    assert int(state.vehicles.target_lane_index[0]) == exit_lane  # LANE_RIGHT onto the exit
    assert bool(info["is_success"]) and float(reward) > 0.99


@pytest.mark.parametrize(
    ("env_id", "config", "message"),
    [
        ("exit-v0", {"lanes_count": 1}, "lanes_count"),
        ("exit-v0", {"goal_reward": 0}, "collision_reward"),
        ("exit-v0", {"vehicles_density": 0}, "vehicles_density"),
        ("highway-v0", {"observation": {"type": "ExitObservation"}}, "ExitObservation"),
        ("merge-v0", {"observation": {"type": "ExitObservation"}}, "ExitObservation"),
    ],
)
def test_bad_exit_config(env_id, config, message):
    with pytest.raises(ValueError, match=message):
        jaxhighway.make(env_id, config)
