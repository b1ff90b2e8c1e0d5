"""TimeToCollision observation: lock-step with highway-env's grid, on hand-placed
vehicles, the config and its errors, the adapters' spaces and the learners' networks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import slow_except

import jaxhighway
from parity.lockstep import run_episode

TTC = {"observation": {"type": "TimeToCollision"}}
MULTI_TTC = {
    "controlled_vehicles": 3,
    "vehicles_count": 20,
    "observation": {"type": "MultiAgentObservation",
                    "observation_config": {"type": "TimeToCollision"}},
    "action": {"type": "MultiAgentAction", "action_config": {"type": "DiscreteMetaAction"}},
}  # fmt: skip


@pytest.mark.parametrize(
    ("env_id", "config", "seed"),
    slow_except(
        [
            ("highway-v0", TTC, 0),
            # 2 Hz: bins of 0.5 s; horizon 5 s -> 10 bins
            (
                "highway-fast-v0",
                {"observation": {"type": "TimeToCollision", "horizon": 5}, "policy_frequency": 2},
                1,
            ),  # fmt: skip
            ("highway-v0", MULTI_TTC, 1),
            # Road networks whose observers have no route: connected roads, lane counts.
            ("merge-v0", TTC, 0),
            ("merge-generic-v1", {**TTC, "lanes_count": 3, "vehicles_count": 8}, 2),
            # Observers following routes (u-turn-v0's in tests/test_two_way_u_turn.py).
            ("roundabout-v0", TTC, 2),
            ("exit-v0", TTC, 1),
        ],
        {2, 3},
    ),
)
def test_lockstep_observation_is_highway_envs(x64, env_id, config, seed):
    r = run_episode(env_id, config, seed, "random")
    assert r.first_divergence is None, r.mismatches
    assert r.max_errors["obs"] == 0.0


def test_reset_from_highway_seed_observes_highway_envs_grid(x64):
    """The seeded reset's observation needs the params (the target speeds) on the highway
    as on the road networks."""
    import gymnasium as gym
    import highway_env  # noqa: F401
    from helpers import seeded_reset_against_highway_env

    for env_id in ("highway-fast-v0", "roundabout-v0"):
        seeded_reset_against_highway_env(gym.make(env_id, config=TTC), 3)


def test_hand_placed_vehicle_marks_its_bins_and_lanes(x64):
    """Ego on lane 1 at 25 m/s (speed index 1), one vehicle 50 m ahead on lane 2 at
    20 m/s: at 25 m/s its centre is reached in 50 / 5 = 10 s (beyond the 10 bins), its
    near point (5 m before) in 9 s (cost 0.5); at 30 m/s in 5 s (bin 5, its +-5 m points
    at 4 and 6 s); never at 20 m/s."""
    from parity import from_highway_env

    env_hw = _highway_env({**TTC, "vehicles_count": 1, "lanes_count": 3})
    env_hw.reset(seed=0)
    u = env_hw.unwrapped
    ego, other = u.road.vehicles
    ego.position, ego.heading, ego.speed = np.array([100.0, 4.0]), 0.0, 25.0
    other.position, other.heading, other.speed = np.array([150.0, 8.0]), 0.0, 20.0
    for v in (ego, other):
        v.lane_index = u.road.network.get_closest_lane_index(v.position, v.heading)
    env, params, state = from_highway_env(env_hw)
    obs = np.asarray(env.observe(state, params))
    np.testing.assert_array_equal(obs, u.observation_type.observe())
    right = obs[:, 2]  # lane 2
    assert (right[0] == 0).all()  # 20 m/s
    np.testing.assert_array_equal(right[1], [0] * 9 + [0.5])
    np.testing.assert_array_equal(right[2, 4:7], [0.5, 1.0, 0.5])
    assert (obs[:, 0] == 0).all() and (obs[:, 1] == 0).all()  # lanes 0 and 1: nothing


def _highway_env(config):
    import gymnasium as gym
    import highway_env  # noqa: F401

    return gym.make("highway-v0", config=config)


def test_off_road_lanes_read_one_and_values_are_bounded():
    env, params = jaxhighway.make("highway-v0", {**TTC, "initial_lane_id": 0})
    obs, state = jax.jit(env.reset)(jax.random.key(0), params)
    assert obs.shape == (3, 3, 10) and obs.dtype == jnp.float32
    np.testing.assert_array_equal(obs[:, 0], 1.0)  # the left of lane 0 is off the road
    obs, *_ = jax.jit(env.step)(jax.random.key(1), state, 1, params)
    assert bool(((obs == 0) | (obs == 0.5) | (obs == 1)).all())


@pytest.mark.parametrize(
    ("config", "error", "match"),
    [
        ({"observation": {"type": "TimeToCollision", "horizon": 0}}, ValueError, "horizon"),
        ({"observation": {"type": "TimeToCollision", "horizon": 0.5}}, ValueError, "horizon"),
        ({"observation": {"type": "TimeToCollision", "cells": 3}}, ValueError, "cells"),
    ],
)
def test_bad_config_is_refused_before_tracing(config, error, match):
    with pytest.raises(error, match=match):
        jaxhighway.make("highway-v0", config)


def test_connected_roads_along_routes_are_highway_envs():
    """`connected_along_route` against `RoadNetwork.is_connected_road(l, other, route,
    depth=3)` on roundabout-v0's network: planned routes (each start lane, each
    destination), every head position (popped routes), every observer road and other
    road, in one jitted vmap."""
    from jaxhighway.routes import NO_ID
    from jaxhighway.scenarios.roundabout import DESTINATIONS
    from jaxhighway.time_to_collision import connected_along_route

    network = _highway_env_of("roundabout-v0").unwrapped.road.network
    env = jaxhighway.make("roundabout-v0")[0]
    spec, table = env.spec, env.route_table
    roads, ids = np.asarray(table.roads), np.asarray(table.lane_ids)
    cases, expected = [], []
    rng = np.random.default_rng(0)
    for lane in rng.choice(spec.num_lanes, 12, replace=False):
        for d in range(len(DESTINATIONS)):
            pairs = zip(roads[lane, d], ids[lane, d], strict=True)
            route = [(*spec.roads[r], None if i == NO_ID else int(i)) for r, i in pairs if r >= 0]
            for head in range(len(route) + 1):
                for road in range(len(spec.roads)):
                    cases.append((roads[lane, d], head, road))
                    expected.append([
                        network.is_connected_road((*spec.roads[road], 0), (*other, 0),
                                                  route=route[head:], depth=3)
                        for other in spec.roads
                    ])  # fmt: skip
    route_roads, heads, observer_roads = (np.array(c) for c in zip(*cases, strict=True))
    ours = jax.jit(
        jax.vmap(connected_along_route, in_axes=(0, 0, 0, None, None)),
    )(route_roads, heads, observer_roads, jnp.asarray(env.road_layers),
      jnp.asarray(env.roads_leaving_end))  # fmt: skip
    expected = np.array(expected)
    without_route = env.road_layers[-1][observer_roads]
    assert (expected != without_route).any()  # the routes matter in these cases
    np.testing.assert_array_equal(np.asarray(ours), expected)


@pytest.mark.parametrize("env_id", ["merge-v0", "roundabout-v0", "exit-v0"])
def test_connected_roads_are_highway_envs(env_id):
    """Every (road, road) pair against `RoadNetwork.is_connected_road(..., depth=3)`."""
    from jaxhighway.time_to_collision import connected_roads

    network = _highway_env_of(env_id).unwrapped.road.network
    spec = jaxhighway.make(env_id)[0].spec
    ours = connected_roads(spec)
    for i, a in enumerate(spec.roads):
        for j, b in enumerate(spec.roads):
            assert ours[i, j] == network.is_connected_road((*a, 0), (*b, 0), depth=3), (a, b)


def _highway_env_of(env_id):
    import gymnasium as gym
    import highway_env  # noqa: F401

    env = gym.make(env_id)
    env.reset(seed=0)
    return env


def test_spaces_and_learner_networks_take_the_grid():
    from algos import dqn, ippo
    from jaxhighway.adapters import JaxHighwayEnv

    gym_env = JaxHighwayEnv("highway-fast-v0", TTC)
    space = gym_env.observation_space
    assert space.shape == (3, 3, 10) and space.low.min() == 0 and space.high.max() == 1
    obs = jnp.zeros((4, 2, 3, 3, 10))
    for algo in (dqn, ippo):
        network = algo.make_network(algo.Config(), 5, obs_ndim=3)
        params = network.init(jax.random.key(0), obs)
        assert algo.greedy_action(network, params, obs).shape == (4, 2)
