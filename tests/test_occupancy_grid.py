"""OccupancyGrid observation: values against highway-env's own OccupancyGridObservation
(its raw float64 grid, NaN cells included, and its float32 / uint8 output) on reset
states, a few steps and hand-placed vehicles; the config and its errors; the adapters'
spaces. The lock-step suites are `python -m parity --suite highway-occupancy ...`."""

import functools

import jax
import numpy as np
import pytest
from helpers import make_hw, set_vehicle, slow_except

import jaxhighway
from jaxhighway.occupancy_grid import max_waypoints, occupancy_grid_values

GRID = {"type": "OccupancyGrid"}
# highway-env's documented example: 7 vehicle features, x and y normalised (and mapped
# back for the cell), vehicles_count (ignored by highway-env and here).
EXAMPLE = {
    "type": "OccupancyGrid",
    "vehicles_count": 15,
    "features": ["presence", "x", "y", "vx", "vy", "cos_h", "sin_h"],
    "features_range": {"x": [-100, 100], "y": [-100, 100], "vx": [-20, 20], "vy": [-20, 20]},
    "grid_size": [[-27.5, 27.5], [-27.5, 27.5]],
    "grid_step": [5, 5],
}
# Cell edges on multiples of the step, every feature, raw values (no clip) as an image.
EVERY_FEATURE = {
    "type": "OccupancyGrid",
    "features": ["presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h", "cos_d",
                 "sin_d", "long_off", "lat_off", "ang_off", "on_road"],
    "features_range": {"x": [-50, 50], "long_off": [0, 1000]},
    "grid_size": [[-25, 25], [-12, 12]],
    "grid_step": [2.5, 4],
}  # fmt: skip
ALIGNED_IMAGE = {
    "type": "OccupancyGrid",
    "features": ["presence", "on_road", "vx"],
    "grid_size": [[-18, 18], [-18, 18]],
    "grid_step": [3, 3],
    "align_to_vehicle_axes": True,
    "as_image": True,
}


def _multi(obs_config, k=3):
    return {
        **jaxhighway.multi_agent_config(k, 10),
        "observation": {"type": "MultiAgentObservation", "observation_config": obs_config},
    }


@functools.cache
def _observe_fns(env):
    """Jitted (output, raw grids) of every observer, for one env (cached per config)."""
    c = env.env_config
    observers = env.controlled if env.multi_agent else env.controlled[:1]

    def raw(state):
        def one(o):
            return occupancy_grid_values(
                state.vehicles, o, c.occupancy_grid, c.lanes_count, env.bit_exact
            )

        return jax.vmap(one)(np.asarray(observers))

    return jax.jit(env.observe), jax.jit(raw)


def _check_against_highway_env(hw, env, state, obs_hw, atol=1e-9):
    """Our output and raw grid against highway-env's, for every observer."""
    observe, raw = _observe_fns(env)
    obs = np.asarray(observe(state))
    u = hw.unwrapped
    kinds = u.observation_type.agents_observation_types if env.multi_agent else [
        u.observation_type
    ]  # fmt: skip
    want_raw = np.stack([k.grid for k in kinds])
    got_raw = np.asarray(raw(state))
    np.testing.assert_array_equal(np.isnan(got_raw), np.isnan(want_raw))
    np.testing.assert_allclose(got_raw, want_raw, rtol=0, atol=atol)
    obs_hw = np.asarray(obs_hw)
    assert obs.dtype == obs_hw.dtype and obs.shape == obs_hw.shape
    if obs.dtype == np.uint8:
        np.testing.assert_array_equal(obs, obs_hw)
    else:
        np.testing.assert_allclose(obs, obs_hw, rtol=0, atol=1e-6)
    return obs


@pytest.mark.parametrize(
    ("env_id", "obs_config", "multi", "seed"),
    [
        ("highway-v0", GRID, False, 0),
        ("highway-fast-v0", EVERY_FEATURE | {"clip": False, "as_image": True}, False, 2),
        ("highway-fast-v0", ALIGNED_IMAGE, False, 3),
        ("highway-v0", GRID, True, 4),
    ],
)
def test_reset_and_steps_are_highway_envs(x64, env_id, obs_config, multi, seed):
    """The reset grid and two random steps' (highway-env drives; the state is read back
    into jaxhighway each step). The documented example and a multi-agent aligned grid
    run in the lock-step suites (`python -m parity --suite highway-fast-occupancy ...`)."""
    from parity import from_highway_env
    from parity.state_translate import state_from_highway_env

    config = _multi(obs_config) if multi else {"observation": obs_config}
    hw = make_hw(env_id, config, seed)
    obs_hw, _ = hw.reset(seed=seed)
    env, _, state = from_highway_env(hw)
    rng = np.random.default_rng(seed)
    for _ in range(2):
        _check_against_highway_env(hw, env, state, obs_hw)
        action = tuple(rng.integers(5, size=3)) if multi else int(rng.integers(5))
        obs_hw, _, terminated, truncated, _ = hw.step(action)
        if terminated or truncated:
            break
        state = state_from_highway_env(hw)


def _placed(obs_config, placements, observer=(100.0, 4.0, 0.0), lanes_count=3):
    """highway-env with its ego at `observer` (x, y, heading) and one traffic vehicle per
    placement (x, y, heading, speed), the jaxhighway env and state mirroring it, and
    highway-env's observation."""
    from parity import from_highway_env

    hw = make_hw("highway-v0", {"observation": obs_config, "vehicles_count": len(placements),
                                "lanes_count": lanes_count}, 0)  # fmt: skip
    u = hw.unwrapped
    ego, *others = u.road.vehicles
    set_vehicle(u.road, ego, position=observer[:2], heading=observer[2], speed=25.0)
    for v, (x, y, heading, speed) in zip(others, placements, strict=True):
        set_vehicle(u.road, v, position=(x, y), heading=heading, speed=speed)
    env, _, state = from_highway_env(hw)
    return hw, env, state, u.observation_type.observe()


def test_hand_placed_cells_first_vehicle_wins_and_zero_is_127(x64):
    """Ego at (100, 4) on the middle of 3 lanes: its cell is (5, 5). Vehicle 1 shares it
    (listed after the ego: the ego wins), vehicles 2 and 3 share cell (7, 5) (vehicle 2
    wins), vehicle 4 is 40 m ahead (beyond 27.5 m: off the grid). The default grid
    marks the lane centres y = 0, 4, 8 (cells 4, 5, 6) along the whole x axis."""
    placements = [(101.0, 5.0, 0.0, 30.0), (110.0, 4.0, 0.0, 21.0), (112.0, 5.5, 0.1, 40.0),
                  (140.0, 4.0, 0.0, 25.0)]  # fmt: skip
    hw, env, state, obs_hw = _placed(GRID, placements)
    presence, vx, _, road = _check_against_highway_env(hw, env, state, obs_hw)
    assert presence.sum() == 2 and presence[5, 5] == 1 and presence[7, 5] == 1
    assert vx[5, 5] == 0.0  # the ego's own relative speed, not vehicle 1's 5 / 80
    np.testing.assert_allclose(vx[7, 5], (21.0 - 25.0) / 80, rtol=1e-6)  # vehicle 2's
    np.testing.assert_array_equal(road[:, [4, 5, 6]], 1.0)
    assert road.sum() == 33
    img = _check_against_highway_env(*_placed(GRID | {"as_image": True}, placements))
    assert img[1, 5, 5] == 127 and img[1, 0, 0] == 0 and img[0, 5, 5] == 255


def test_aligned_grid_rotates_cells_not_velocities(x64):
    """A heading of 0.4 rad turns the cells (and the lane-centre waypoints) but not the
    velocities (`to_dict` is in world axes)."""
    placements = [(108.0, 8.0, 0.2, 20.0), (95.0, 1.0, -0.1, 27.0), (104.0, 0.0, 0.0, 26.0)]
    config = ALIGNED_IMAGE | {"as_image": False, "features": ["presence", "vx", "vy", "on_road"]}
    hw, env, state, obs_hw = _placed(config, placements, observer=(100.0, 4.0, 0.4))
    _check_against_highway_env(hw, env, state, obs_hw)


@pytest.mark.parametrize("x", [1.0, 57.3, 9_950.0, 211.1])
def test_road_waypoints_near_the_road_ends_and_arange_lengths(x64, x):
    """Waypoints clipped to [0, 10000] near the road's ends, and np.arange's length: at
    x = 211.1, (x + 100) - (x - 100) rounds above 200 and the lane gets 41 waypoints, not
    40 (the 41st, 100 m ahead, shows on a grid wider than the 100 m range)."""
    assert len(np.arange(211.1 - 100, 211.1 + 100, 5)) == 41
    config = {"type": "OccupancyGrid", "features": ["on_road"], "grid_size": [[-110, 110],
              [-6, 6]], "grid_step": [5, 2]}  # fmt: skip
    hw, env, state, obs_hw = _placed(config, [], observer=(x, 4.0, 0.0))
    _check_against_highway_env(hw, env, state, obs_hw)
    assert max_waypoints(env.env_config.occupancy_grid) >= 41


def test_multi_agent_shapes_under_jit_vmap():
    env, params = jaxhighway.make("highway-fast-v0", {**_multi(EXAMPLE, 2), "vehicles_count": 4})
    keys = jax.random.split(jax.random.key(0), 4)
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    assert obs.shape == (4, 2, 7, 11, 11) == (4, *env.observation_shape)
    assert obs.dtype == np.float32 and bool((np.abs(obs) <= 1).all())
    assert bool((obs[:, :, 0, 5, 5] == 1).all())  # each agent sees itself at the centre


@pytest.mark.parametrize(
    ("obs_config", "match"),
    [
        ({"grid_step": [0, 5]}, "grid_step"),
        ({"grid_step": [-5, 5]}, "grid_step"),
        ({"grid_step": [5]}, "grid_step"),
        ({"grid_step": "5"}, "grid_step"),
        ({"grid_step": [100, 5]}, "grid_step"),  # wider than the grid: no cell
        ({"grid_step": [float("nan"), 5]}, "grid_step"),
        ({"grid_step": [0.001, 0.001]}, "grid_step"),  # 55,000^2 cells
        ({"grid_size": [[10, -10], [-5, 5]]}, "grid_size"),
        ({"grid_size": [[-10, 10]]}, "grid_size"),
        ({"grid_size": [[-10, 10], [-5, float("inf")]]}, "grid_size"),
        ({"features": []}, "features"),
        ({"features": "presence"}, "features"),
        ({"features": ["presence", "speed"]}, "speed"),
        ({"features_range": {"speed": [0, 1]}}, "speed"),
        ({"features_range": {"vx": [1, 1]}}, "features_range"),
        ({"features_range": [[-1, 1]]}, "features_range"),
        ({"clip": "yes"}, "clip"),
        ({"as_image": 2}, "as_image"),
        ({"align_to_vehicle_axes": None}, "align_to_vehicle_axes"),
        ({"cells": 16}, "cells"),
    ],
)
def test_bad_config_is_refused_before_tracing(obs_config, match):
    with pytest.raises(ValueError, match=match):
        jaxhighway.make("highway-v0", {"observation": GRID | obs_config})


def test_absolute_is_not_implemented():
    with pytest.raises(NotImplementedError, match="absolute"):
        jaxhighway.make("highway-v0", {"observation": GRID | {"absolute": True}})


@pytest.mark.parity
@pytest.mark.parametrize(
    ("env_id", "obs_config", "seed"),
    slow_except([
        # circular lanes' waypoints, every feature (intentions along the routes), raw
        ("roundabout-v0", EVERY_FEATURE | {"clip": False, "as_image": True}, 0),
        ("merge-v0", ALIGNED_IMAGE, 1),  # the sine lane, rotated cells
        ("u-turn-v0", EXAMPLE, 0),
    ], {0}),
)  # fmt: skip
def test_steps_on_road_networks_are_highway_envs(x64, env_id, obs_config, seed):
    """The observation of highway-env's state (read back each step) along a random-action
    episode, to the bit (lock-step episodes: `python -m parity --suite merge-occupancy
    ...`; there an ulp of position drift may move a vehicle or waypoint sitting on a cell
    edge, as EVERY_FEATURE's edges are on purpose)."""
    from parity import from_highway_env
    from parity.state_translate import state_from_highway_env

    hw = make_hw(env_id, {"observation": obs_config}, seed)
    obs_hw, _ = hw.reset(seed=seed)
    env, params, state = from_highway_env(hw)
    observe = jax.jit(env.observe)
    rng = np.random.default_rng(seed)
    for step in range(12):
        obs = np.asarray(observe(state, params))
        assert obs.dtype == obs_hw.dtype and obs.shape == obs_hw.shape
        if obs.dtype == np.uint8:
            np.testing.assert_array_equal(obs, obs_hw, err_msg=f"step {step}")
        else:  # under jit XLA folds lmap's constants (an ulp); NaN cells are 0 in both
            np.testing.assert_allclose(obs, obs_hw, rtol=0, atol=1e-6, err_msg=f"step {step}")
        obs_hw, _, terminated, truncated, _ = hw.step(int(rng.integers(5)))
        if terminated or truncated:
            break
        state = state_from_highway_env(hw)
    assert step > 3


def test_defaults_and_ignored_keys_are_highway_envs():
    """None options take the class defaults; an empty features_range too (highway-env's
    `if not self.features_range`); Kinematics keys pass through **kwargs unused."""
    ignored = {"features_range": {}, "vehicles_count": 15, "normalize": False}
    env, _ = jaxhighway.make("highway-v0", {"observation": GRID | ignored})
    grid = env.env_config.occupancy_grid
    assert grid.features == ("presence", "vx", "vy", "on_road")
    assert grid.grid_size == ((-27.5, 27.5), (-27.5, 27.5)) and grid.grid_step == (5.0, 5.0)
    assert grid.ranges == {"vx": (-80.0, 80.0), "vy": (-80.0, 80.0)}
    assert env.observation_shape == (4, 11, 11)


def test_adapter_spaces_follow_highway_envs():
    """Box(-inf, inf, float32), or Box(0, 255, uint8) as an image, as highway-env's
    `OccupancyGridObservation.space()`."""
    from jaxhighway.adapters import JaxHighwayEnv
    from jaxhighway.adapters.gymnax import GymnaxHighway
    from jaxhighway.adapters.spaces import Box

    space = JaxHighwayEnv("highway-fast-v0", {"observation": GRID}).observation_space
    assert space.shape == (4, 11, 11) and space.dtype == np.float32
    assert np.isneginf(space.low).all() and np.isposinf(space.high).all()
    gym_env = JaxHighwayEnv("highway-fast-v0", {"observation": ALIGNED_IMAGE, "vehicles_count": 4})
    space = gym_env.observation_space
    assert space.dtype == np.uint8 and space.low.min() == 0 and space.high.max() == 255
    obs, _ = gym_env.reset(seed=0)
    assert obs.dtype == np.uint8 and space.contains(obs)
    box = GymnaxHighway("highway-fast-v0", {"observation": ALIGNED_IMAGE}).observation_space()
    assert np.dtype(box.dtype) == np.uint8 and box.shape == (3, 12, 12)
    # The adapters' own Box (without gymnax) samples integer dtypes too.
    sample = Box(0, 255, (3, 12, 12), np.uint8).sample(jax.random.key(0))
    assert sample.dtype == np.uint8 and int(sample.max()) > 200
