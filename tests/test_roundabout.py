"""roundabout-v0 / roundabout-v1: the road, routes (planning, following, popping),
lock-step with highway-env, the seeded reset, intentions, multi-agent, config."""

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway
from jaxhighway.road_following import next_lane, topology
from jaxhighway.routes import route_table, shortest_path
from jaxhighway.scenarios.roundabout import DESTINATIONS, make_road
from parity.lockstep import run_episode


def _highway_env(env_id="roundabout-v0", config=None):
    import gymnasium as gym
    import highway_env  # noqa: F401

    return gym.make(env_id, config=config or {})


def test_road_is_highway_envs():
    hw = _highway_env().unwrapped
    hw.reset(seed=0)
    net, spec = make_road(), make_road().spec()
    names = [(f, t, i) for f, tos in hw.road.network.graph.items() for t, lanes in tos.items()
             for i in range(len(lanes))]  # fmt: skip
    assert list(spec.names) == names and len(names) == 32
    rng = np.random.default_rng(0)
    for (f, t, i), (_, ours) in zip(names, net.lanes(), strict=True):
        theirs = hw.road.network.get_lane((f, t, i))
        assert ours.length == theirs.length
        for s, r in rng.uniform([-5, -3], [ours.length + 5, 3], (5, 2)):
            np.testing.assert_array_equal(ours.position(s, r), theirs.position(s, r))
            assert ours.heading_at(s) == theirs.heading_at(s)


def test_shortest_paths_are_highway_envs_bfs():
    hw = _highway_env().unwrapped
    hw.reset(seed=0)
    spec = make_road().spec()
    nodes = sorted({n for road in spec.roads for n in road})
    for start in nodes:
        for goal in nodes:
            assert shortest_path(spec, start, goal) == hw.road.network.shortest_path(start, goal)


def test_next_lane_follows_and_pops_the_route_as_highway_env(x64):
    """From every lane, for every destination's route, near the lane's end: the lane
    chosen and the route left after highway-env's `next_lane` (which pops in place)."""
    hw = _highway_env().unwrapped
    hw.reset(seed=0)
    hw_net = hw.road.network
    net = make_road()
    spec = net.spec()
    table, topo = net.table(jnp.float64), topology(spec, False, jnp.float64)
    routes = route_table(spec, DESTINATIONS)
    lanes, dests, points, want_lane, want_route = [], [], [], [], []
    for k, name in enumerate(spec.names):
        lane = net.get_lane(name)
        for d, destination in enumerate(DESTINATIONS):
            path = hw_net.shortest_path(name[1], destination)
            for r in (-1.5, 0.0, 2.0):
                p = lane.position(lane.length - 1, r)
                route = [name] + [(a, b, None) for a, b in zip(path, path[1:], strict=False)]
                got = hw_net.next_lane(name, route=route, position=p)
                lanes.append(k)
                dests.append(d)
                points.append(p)
                want_lane.append(spec.lane_id(got))
                want_route.append(len(route))
    lanes, dests = jnp.asarray(lanes), jnp.asarray(dests)
    route = routes.plan(lanes, dests)
    got_lane, got_route = next_lane(table, topo, lanes, jnp.asarray(np.array(points)), False,
                                    route)  # fmt: skip
    np.testing.assert_array_equal(np.asarray(got_lane), want_lane)
    remaining = np.sum(np.asarray(route.roads) >= 0, -1) - np.asarray(got_route.head)
    np.testing.assert_array_equal(remaining, want_route)


@pytest.mark.parametrize(
    ("env_id", "policy", "seeds"),
    H.slow_except([("roundabout-v0", "lanes", range(1)), ("roundabout-v1", "idle", range(1))], {0}),
)
def test_lockstep_with_highway_env(x64, env_id, policy, seeds):
    """Every vehicle, its lanes, crashes and remaining route, observation and reward at
    every step (the random policy's stops at 0 m/s are knife-edges in the default mode:
    tests/bit_exact_checks.py holds them)."""
    for seed in seeds:
        r = run_episode(env_id, {}, seed, policy)
        assert r.first_divergence is None, (seed, r.mismatches)
        assert r.first_over_tolerance is None, (seed, r.mismatches)


def test_reset_from_highway_seed_is_highway_envs_reset(x64):
    for seed in range(3):
        for config in ({}, {"incoming_vehicle_destination": 1}):
            H.seeded_reset_against_highway_env(_highway_env(config=config), seed)


def test_intentions_point_to_the_route_end(x64):
    """cos_d, sin_d: highway-env's direction to the end of each vehicle's route."""
    config = {
        "observation": {
            "type": "Kinematics",
            "features": ["presence", "x", "y", "cos_d", "sin_d"],
            "absolute": True,
            "observe_intentions": True,
        }
    }
    r = run_episode("roundabout-v0", config, 1, "lanes")
    assert r.first_divergence is None and r.first_over_tolerance is None, r.mismatches
    env, params = jaxhighway.make("roundabout-v0", config)
    obs, _ = env.reset(jax.random.key(0), params)
    obs = np.asarray(obs)
    present = obs[:, 0] == 1
    assert present[0] and present.sum() >= 2
    # Every observed vehicle has a destination: a unit direction.
    np.testing.assert_allclose(np.hypot(obs[present, 3], obs[present, 4]), 1, atol=1e-6)


def _multi_agent_roundabout():
    return jaxhighway.make("roundabout-v0", jaxhighway.multi_agent_config(4, None, "roundabout-v0"))


def test_multi_agent_roundabout_spawns_one_agent_per_entry():
    env, params = _multi_agent_roundabout()
    assert env.num_agents == 4 and env.observation_shape == (4, 5, 5)
    _, state = env.reset(jax.random.key(1), params)
    spawn = [(2, 45), (-2, -45), (-45, 2), (45, -2)]  # 125 m down each entry's straight
    np.testing.assert_allclose(np.asarray(state.vehicles.position[:4]), spawn, atol=1e-5)


@pytest.mark.slow  # the default suite's time budget: merge's multi-agent jit test runs
def test_multi_agent_roundabout_in_users_jit():
    env, params = _multi_agent_roundabout()

    @jax.jit
    def rollout(key):
        keys = jax.random.split(key, 8)
        obs, state = jax.vmap(env.reset, (0, None))(keys, params)

        def step(state, k):
            actions = jax.random.randint(k, (8, 4), 0, 5)
            obs, state, reward, term, trunc, info = jax.vmap(env.step, (0, 0, 0, None))(
                jax.random.split(k, 8), state, actions, params
            )
            return state, (obs, reward, info["done"], state.vehicles.route.head)

        return jax.lax.scan(step, state, jax.random.split(key, 24))[1]

    obs, reward, done, head = rollout(jax.random.key(0))
    assert obs.shape == (24, 8, 4, 5, 5) and reward.shape == (24, 8, 4)
    assert np.all(np.isfinite(np.asarray(reward))) and np.all(np.isfinite(np.asarray(obs)))
    assert bool(jnp.any(done)) and int(jnp.max(head)) >= 2  # routes are driven and popped


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"controlled_vehicles": 5}, "controlled_vehicles"),
        ({"incoming_vehicle_destination": 3}, "incoming_vehicle_destination"),
        ({"incoming_vehicle_destination": "exr"}, "incoming_vehicle_destination"),
        ({"duration": 0}, "duration"),
        ({"collision_reward": 0.2}, "collision_reward"),
        ({"lanes_count": 3}, "unknown config key"),
    ],
)
def test_bad_roundabout_config(config, message):
    with pytest.raises(ValueError, match=message):
        jaxhighway.make("roundabout-v0", config)
