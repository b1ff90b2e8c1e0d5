"""merge-generic-v0/v1 and roundabout-generic-v0/v1: the configurable roads, the spawn
with retries (absent slots where a vehicle finds no spot), lock-step with highway-env,
the seeded reset, config errors."""

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway
from jaxhighway.scenarios import merge_generic, roundabout_generic
from parity.lockstep import run_episode

# Dense enough that some traffic vehicles find no spot in their 10 tries.
DENSE = {
    "merge-generic-v0": {"lanes_count": 1, "vehicles_count": 12, "before_merge_length": 60,
                         "converge_merge_length": 40, "parallel_merge_length": 40},
    "roundabout-generic-v0": {"roundabout_lanes": 1, "vehicles_count": 25},
}  # fmt: skip
MAKE_ROAD = {"merge-generic-v0": lambda cfg: merge_generic.make_road(cfg)[0],
             "roundabout-generic-v0": roundabout_generic.make_road}  # fmt: skip


def _highway_env(env_id, config=None):
    import gymnasium as gym
    import highway_env  # noqa: F401

    return gym.make(env_id, config=config or {})


@pytest.mark.parametrize("env_id", list(DENSE))
@pytest.mark.parametrize("dense", [False, True])
def test_road_is_highway_envs(env_id, dense):
    config = DENSE[env_id] if dense else {}
    hw = _highway_env(env_id, config).unwrapped
    hw.reset(seed=0)
    net = MAKE_ROAD[env_id](hw.config)
    names = [(f, t, i) for f, tos in hw.road.network.graph.items() for t, lanes in tos.items()
             for i in range(len(lanes))]  # fmt: skip
    assert list(net.spec().names) == names
    for (f, t, i), (_, ours) in zip(names, net.lanes(), strict=True):
        theirs = hw.road.network.get_lane((f, t, i))
        assert (ours.length, ours.speed_limit, ours.forbidden) == (
            theirs.length, theirs.speed_limit, theirs.forbidden,
        )  # fmt: skip
        for s in (0.0, 0.5 * ours.length, ours.length):
            np.testing.assert_array_equal(ours.position(s, 1.5), theirs.position(s, 1.5))


@pytest.mark.parametrize(
    ("env_id", "config", "policy", "seed"),
    H.slow_except(
        [
            ("merge-generic-v0", {}, "random", 0),
            ("merge-generic-v1", DENSE["merge-generic-v0"], "lanes", 1),
            ("roundabout-generic-v0", {}, "random", 0),
            # (seed 3, where the slow ego's steering amplifies a last-bit difference, is
            # bit-exact mode's: tests/bit_exact_checks.py)
            ("roundabout-generic-v1", DENSE["roundabout-generic-v0"], "random", 1),
        ],
        {2},
    ),
)
def test_lockstep_with_highway_env(x64, env_id, config, policy, seed):
    """Every present vehicle (routes included), observation, reward and termination at
    every step of a full episode; the dense configs have absent slots."""
    r = run_episode(env_id, config, seed, policy)
    assert r.first_divergence is None, (seed, r.mismatches)
    assert r.first_over_tolerance is None, (seed, r.mismatches)


@pytest.mark.parametrize("env_id", list(DENSE))
def test_reset_from_highway_seed_is_highway_envs_reset(x64, env_id):
    """Absent slots included, and the dense configs do leave some out (bit for bit in
    bit-exact mode: `python -m parity.reset_equality`)."""
    absent = 0
    for seed in range(2):  # the default configs: python -m parity.reset_equality --env-ids
        for config in (DENSE[env_id],):
            hw = _highway_env(env_id, config)
            state = H.seeded_reset_against_highway_env(hw, seed)
            present = np.asarray(state.vehicles.present)
            assert present.sum() == len(hw.unwrapped.road.vehicles)
            absent += int((~present).sum())
    assert absent > 0


@pytest.mark.parametrize("env_id", list(DENSE))
def test_device_spawn_keeps_highway_envs_rules(env_id):
    """Present vehicles first and clear of one another by highway-env's rule, absent ones
    standing still and out of every interaction; about as many placed as highway-env's."""
    env, params = jaxhighway.make(env_id, DENSE[env_id])
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(
        jax.random.split(jax.random.key(0), 64), params
    )
    v = jax.tree.map(np.asarray, state.vehicles)
    present = v.present
    assert (np.diff(present.astype(int), axis=1) <= 0).all()  # a prefix
    assert (~present).any() and present.all(axis=1).sum() < 64
    assert (v.speed[~present] == 0).all() and not v.check_collisions[~present].any()
    for p, pos in zip(present, v.position, strict=True):
        pos = pos[p]
        if env_id.startswith("roundabout"):  # 7 m apart in the plane (the agent included)
            d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
            assert (d[np.triu_indices(len(pos), 1)] >= 7.0 - 1e-4).all()
        else:  # 15 m apart on each highway lane (the merger on its ramp aside)
            pos = pos[:-1]
            same = pos[:, None, 1] == pos[None, :, 1]
            gap = np.abs(pos[:, None, 0] - pos[None, :, 0])
            assert (gap[same & ~np.eye(len(pos), dtype=bool)] > 15.0 - 1e-3).all()
    ours = present.sum(axis=1).mean()
    theirs = []
    for seed in range(30):
        hw = _highway_env(env_id, DENSE[env_id])
        hw.reset(seed=seed)
        theirs.append(len(hw.unwrapped.road.vehicles))
    assert abs(ours - np.mean(theirs)) < 1.5, (ours, np.mean(theirs))


def test_absent_vehicles_are_not_neighbours_obstacles_or_observed():
    """An absent slot parked right in front of the ego changes nothing."""
    env, params = jaxhighway.make("merge-generic-v0", {"vehicles_count": 2})
    _, state = env.reset(jax.random.key(1), params)
    v = state.vehicles
    ahead = v.position[0] + jnp.asarray([6.0, 0.0])
    crowded = v.replace(
        position=v.position.at[-2].set(ahead), speed=v.speed.at[-2].set(0.0),
        present=v.present.at[-2].set(False),
    )  # fmt: skip
    crowded = crowded.replace(check_collisions=crowded.present)
    step = jax.jit(env.step_env)
    lone = state.replace(vehicles=crowded.replace(position=v.position.at[-2].set(-1e3)))
    a = step(jax.random.key(0), state.replace(vehicles=crowded), 1, params)
    b = step(jax.random.key(0), lone, 1, params)
    for field in ("position", "speed", "crashed", "target_lane_index"):
        np.testing.assert_array_equal(getattr(a[1].vehicles, field)[:-2],
                                      getattr(b[1].vehicles, field)[:-2])  # fmt: skip
    np.testing.assert_array_equal(a[0], b[0])
    assert not bool(a[1].vehicles.crashed[0])
    np.testing.assert_array_equal(a[1].vehicles.position[-2], ahead)


@pytest.mark.parametrize(
    ("env_id", "key", "value"),
    [
        ("merge-generic-v0", "after_merge_length", 80),
        ("merge-generic-v0", "lanes_count", 0),
        ("merge-generic-v0", "converge_merge_length", -1),
        ("merge-generic-v0", "vehicles_count", 101),
        ("merge-generic-v0", "controlled_vehicles", 3),  # 1 lane: 2 agent spots
        ("roundabout-generic-v0", "roundabout_lanes", 0),
        ("roundabout-generic-v0", "roundabout_radius", 0),
        ("roundabout-generic-v0", "incoming_vehicle_destination", -1),
    ],
)
def test_bad_config_names_the_key(env_id, key, value):
    config = {key: value}
    if key == "controlled_vehicles":
        config["lanes_count"] = 1
    with pytest.raises(ValueError, match=key):
        jaxhighway.make(env_id, config)


@pytest.mark.slow  # the default suite's time budget (merge's and roundabout's run)
def test_multi_agent_generic_scenarios_run_inside_jit():
    for env_id in DENSE:
        env, params = jaxhighway.make(env_id, jaxhighway.multi_agent_config(3, 4, env_id))
        obs, state = env.reset(jax.random.key(0), params)
        obs, state, reward, terminated, truncated, _ = jax.jit(env.step)(
            jax.random.key(1), state, jnp.ones(3, jnp.int32), params
        )
        assert obs.shape[0] == 3 and reward.shape == (3,) and np.isfinite(np.asarray(reward)).all()
        assert bool(state.vehicles.present[:3].all())
