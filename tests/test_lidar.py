"""LidarObservation: values against highway-env's own LidarObservation on reset states,
a few steps and hand-placed vehicles (a sector's nearest vehicle, corners spanning the
+-pi wrap, the float32 grid's comparisons); the config and its errors; the spaces. The
lock-step suites are `python -m parity --suite highway-lidar ...`."""

import jax
import numpy as np
import pytest
from helpers import make_hw, set_vehicle

import jaxhighway

LIDAR = {"type": "LidarObservation"}


def _multi(obs_config, k=3):
    return {
        **jaxhighway.multi_agent_config(k, 10),
        "observation": {"type": "MultiAgentObservation", "observation_config": obs_config},
    }


def _check(env, state, obs_hw):
    obs = np.asarray(jax.jit(env.observe)(state))
    obs_hw = np.asarray(obs_hw)
    assert obs.dtype == obs_hw.dtype == np.float32 and obs.shape == obs_hw.shape
    np.testing.assert_array_equal(obs, obs_hw)
    return obs


@pytest.mark.parametrize(
    ("env_id", "config", "seed"),
    [
        ("highway-v0", {"observation": LIDAR}, 0),
        (
            "highway-fast-v0",
            _multi(LIDAR | {"cells": 7, "maximum_range": 35, "normalize": False}),
            1,
        ),  # fmt: skip
    ],
)
def test_reset_and_steps_are_highway_envs(x64, env_id, config, seed):
    """The reset observation and two random steps' (highway-env drives; its state is
    read back each step). Equal to the bit in the default float64 mode too."""
    from parity import from_highway_env
    from parity.state_translate import state_from_highway_env

    hw = make_hw(env_id, config, seed)
    obs_hw, _ = hw.reset(seed=seed)
    env, _, state = from_highway_env(hw)
    rng = np.random.default_rng(seed)
    for _ in range(2):
        _check(env, state, obs_hw)
        action = tuple(rng.integers(5, size=3)) if env.multi_agent else int(rng.integers(5))
        obs_hw, _, terminated, truncated, _ = hw.step(action)
        if terminated or truncated:
            break
        state = state_from_highway_env(hw)


def _placed(obs_config, placements, observer=(100.0, 4.0, 0.0, 25.0)):
    """highway-env with its ego at `observer` (x, y, heading, speed) and one traffic
    vehicle per placement (x, y, heading, speed); the jaxhighway env and state mirroring
    it; highway-env's observation."""
    from parity import from_highway_env

    hw = make_hw("highway-v0", {"observation": obs_config, "vehicles_count": len(placements)})
    u = hw.unwrapped
    ego, *others = u.road.vehicles
    set_vehicle(u.road, ego, position=observer[:2], heading=observer[2], speed=observer[3])
    for v, (x, y, heading, speed) in zip(others, placements, strict=True):
        set_vehicle(u.road, v, position=(x, y), heading=heading, speed=speed)
    env, _, state = from_highway_env(hw)
    return env, state, u.observation_type.observe()


def test_hand_placed_sectors(x64):
    """Ego at (100, 4) at 25 m/s. Ahead at 20 m on its lane, 20 m/s: sector 0 reads
    its rear face, 17.5 m, -5 m/s. Behind at 15 m (beyond the far one at 30 m): sector 8
    (west) reads 12.5 m, its corners straddle +-pi (the wrap). A vehicle beyond 60 m is
    not seen; the sectors nothing covers read [1, 1] (the range in both columns)."""
    placements = [(120.0, 4.0, 0.0, 20.0), (70.0, 4.0, 0.0, 30.0), (85.0, 4.0, 0.0, 22.0),
                  (170.0, 8.0, 0.0, 30.0)]  # fmt: skip
    env, state, obs_hw = _placed(LIDAR | {"normalize": False}, placements)
    obs = _check(env, state, obs_hw)
    np.testing.assert_allclose(obs[0], [17.5, -5.0], rtol=1e-6)
    np.testing.assert_allclose(obs[8], [12.5, 3.0], rtol=1e-6)  # (22 - 25) along -x
    assert (obs[4] == 60).all() and (obs[12] == 60).all()  # south, north: nothing


def test_rotated_vehicles_and_a_heading_observer(x64):
    """Headed vehicles (their corners rotate) around an observer turning at 0.3 rad;
    relative velocities along the world-axis rays."""
    placements = [(110.0, 8.0, 0.4, 20.0), (95.0, 0.0, -0.3, 27.0), (104.0, 1.0, 2.8, 10.0),
                  (92.0, 7.0, 0.1, 31.0), (130.0, 4.5, -0.05, 24.0)]  # fmt: skip
    _check(*_placed(LIDAR | {"cells": 24}, placements, observer=(100.0, 4.0, 0.3, 26.0)))


def test_shapes_and_spaces():
    from jaxhighway.adapters import JaxHighwayEnv

    env, params = jaxhighway.make("highway-fast-v0", {**_multi(LIDAR, 2), "vehicles_count": 4})
    keys = jax.random.split(jax.random.key(0), 3)
    obs, _ = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    assert obs.shape == (3, 2, 16, 2) == (3, *env.observation_shape)
    assert obs.dtype == np.float32 and bool((obs[..., 0] <= 1).all())
    space = JaxHighwayEnv("highway-fast-v0", {"observation": LIDAR}).observation_space
    assert space.shape == (16, 2) and space.low.min() == -1 and space.high.max() == 1
    config = {"observation": LIDAR | {"normalize": False, "maximum_range": 40}}
    space = JaxHighwayEnv("highway-fast-v0", config).observation_space
    assert space.low.min() == -40 and space.high.max() == 40


@pytest.mark.parametrize(
    ("obs_config", "match"),
    [
        ({"cells": 0}, "cells"),
        ({"cells": 1.5}, "cells"),
        ({"cells": "16"}, "cells"),
        ({"maximum_range": 0}, "maximum_range"),
        ({"maximum_range": -60}, "maximum_range"),
        ({"maximum_range": float("nan")}, "maximum_range"),
        ({"normalize": "yes"}, "normalize"),
        ({"grid_step": [5, 5]}, "grid_step"),
    ],
)
def test_bad_config_is_refused(obs_config, match):
    with pytest.raises(ValueError, match=match):
        jaxhighway.make("highway-v0", {"observation": LIDAR | obs_config})


def test_road_network_obstacles_are_traced_as_highway_env_traces_them(x64):
    """On merge-v0 the static obstacle (road.objects, 2 x 2 m, speed 0) is traced after
    the vehicles: with the ego 15 m behind it on the merge lane, its sectors read its
    distance and the ego's closing speed, equal to highway-env's grid to the bit."""
    from parity import from_highway_env

    hw = make_hw("merge-v0", {"observation": LIDAR})
    u = hw.unwrapped
    obstacle = u.road.objects[0]
    set_vehicle(u.road, u.vehicle, position=obstacle.position - np.array([15.0, 0.0]),
                heading=0.0, speed=20.0)  # fmt: skip
    env, params, state = from_highway_env(hw)
    obs = np.asarray(jax.jit(env.observe)(state, params))
    obs_hw = u.observation_type.observe()
    np.testing.assert_array_equal(obs, obs_hw)
    ahead = obs[0]  # sector 0: east, along the lane
    np.testing.assert_allclose(ahead * 60, [14.0, -20.0], rtol=1e-6)  # 15 m - 1 m, -20 m/s
