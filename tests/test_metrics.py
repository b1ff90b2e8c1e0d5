"""Driving metrics (`jaxhighway.metrics`) on hand-built states and series, inside the
user's jit/vmap, and on a highway-env episode recorded the same way."""

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway
from jaxhighway import metrics as M


def _two_vehicles(other_position, other_heading=0.0, crashed=True):
    """Ego at (100, 4) heading 0 at 20 m/s and one other vehicle, both on lane 1."""
    env, params = jaxhighway.make("highway-v0", {"vehicles_count": 1, "lanes_count": 3})
    _, state = env.reset(jax.random.key(0), params)
    v = state.vehicles
    position = jnp.array([[100.0, 4.0], other_position])
    return v.replace(
        position=position,
        heading=jnp.array([0.0, other_heading]),
        speed=jnp.array([20.0, 15.0]),
        lane_index=jnp.array([1, 1], jnp.int32),
        crashed=jnp.array([crashed, crashed]),
    ), env


def _row(vehicles, env, done=False, on_road=True):
    info = {"on_road": jnp.array([on_road]), "done": jnp.asarray(done)}
    return M.record_step(vehicles, vehicles, env.controlled, info, jnp.array([True]), 1.0)


def _stack(*rows):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *rows)


@pytest.mark.parametrize(
    "other, heading, kind",
    [
        ((104.5, 4.2), 0.0, "front"),  # the ego ran into the vehicle ahead
        ((95.5, 3.9), 0.0, "rear"),  # hit from behind
        ((101.0, 5.9), 0.3, "side"),  # side-swipe from the left lane
        ((99.0, 2.1), -0.2, "side"),
    ],
)
def test_collision_type_from_the_geometry_at_impact(other, heading, kind):
    v, env = _two_vehicles(other, heading)
    free, _ = _two_vehicles((300.0, 4.0), crashed=False)
    record = _stack(_row(free, env), _row(v, env), _row(v, env, done=True))
    types = np.asarray(M.collision_types(record))
    np.testing.assert_array_equal(types, np.eye(3)[M.COLLISION_TYPES.index(kind)])
    assert float(M.collision_rate(record)) == 1.0
    assert float(M.completion_rate(record)) == 0.0


def test_completion_off_road_and_no_crash():
    free, env = _two_vehicles((300.0, 4.0), crashed=False)
    complete = _stack(_row(free, env), _row(free, env, done=True))
    off = _stack(_row(free, env, on_road=False), _row(free, env, done=True))
    unfinished = _stack(_row(free, env), _row(free, env))
    assert float(M.completion_rate(complete)) == 1.0
    assert float(M.completion_rate(off)) == 0.0 and float(M.off_road_rate(off)) == 1.0
    assert float(M.completion_rate(unfinished)) == 0.0
    np.testing.assert_array_equal(M.collision_types(complete), [0, 0, 0])


def test_headway_ttc_distance_density():
    v, env = _two_vehicles((125.0, 4.0), crashed=False)  # 20 m gap, closing at 5 m/s
    row = _row(v, env)
    assert float(row.front_gap[0]) == 20.0 and float(row.closing_speed[0]) == 5.0
    record = _stack(row)
    np.testing.assert_allclose(M.time_headway(record)["mean"], 1.0)
    np.testing.assert_allclose(M.time_to_collision(record)["mean"], 4.0)
    np.testing.assert_allclose(M.neighbour_distance(record), 25.0)
    np.testing.assert_allclose(M.density(record), 1 / 0.2)  # one vehicle per 200 m
    behind, _ = _two_vehicles((80.0, 4.0), crashed=False)
    assert not np.isfinite(float(_row(behind, env).front_gap[0]))
    assert float(M.time_headway(_stack(_row(behind, env)))["fraction_of_steps"]) == 0.0


def test_acceleration_and_jerk_histograms_of_a_known_series():
    free, env = _two_vehicles((300.0, 4.0), crashed=False)
    accelerations = [0.1, 0.5, 1.5, 3.0, -0.2, -2.5]
    rows = [_row(free, env).replace(acceleration=jnp.array([a])) for a in accelerations]
    record = _stack(*rows)
    np.testing.assert_allclose(M.acceleration_histogram(record), [2 / 6, 1 / 6, 1 / 6, 2 / 6])
    # |da| per 0.5 s step: 0.8, 2, 3, 6.4, 4.6 m/s3 in bins <1, 1-3, 3-10, >= 10
    np.testing.assert_allclose(M.jerk_histogram(record, 0.5), [1 / 5, 1 / 5, 3 / 5, 0])
    masked = record.replace(valid=record.valid.at[3].set(False))
    np.testing.assert_allclose(M.acceleration_histogram(masked), [2 / 5, 1 / 5, 1 / 5, 1 / 5])


def test_rollout_metrics_inside_user_vmap():
    """A rollout and its summary vmapped over seeds in the caller's own jit."""
    env, params = jaxhighway.make("highway-fast-v0", {"duration": 5})

    def policy(key, obs):
        return jnp.asarray(3, jnp.int32)  # FASTER

    @jax.jit
    def run(keys):
        def one(key):
            record, ret = M.rollout(env, params, policy, key, num_episodes=8)
            return M.summarize(record, 1.0), ret

        return jax.vmap(one)(keys)

    summary, ret = run(jax.random.split(jax.random.key(0), 2))
    assert ret.shape == (2, 8, 1)
    for name in ("completion_rate", "collision_rate", "off_road_rate"):
        assert summary[name].shape == (2,) and np.all((summary[name] >= 0) & (summary[name] <= 1))
    np.testing.assert_allclose(
        summary["completion_rate"] + summary["collision_rate"], 1.0, atol=1e-6
    )  # on this road, every episode either crashes or runs to its 5 s
    np.testing.assert_allclose(np.sum(summary["acceleration_histogram"], -1), 1.0, atol=1e-6)
    assert np.all(summary["mean_speed"] > 20)


def test_highway_env_episode_metrics_equal_jaxhighways():
    """The same episode in both simulators (lock-step, float64) gives the same metrics."""
    from parity import from_highway_env
    from parity.driving_metrics import record_highway_env_episode

    actions = np.random.default_rng(4).integers(5, size=30)
    with H.x64():
        hw = H.make_hw("highway-fast-v0", {"duration": 30}, seed=4)
        env, params, state = from_highway_env(hw)
        controlled = jnp.asarray(env.controlled)
        rows, alive, running = [], jnp.array([True]), True
        step = jax.jit(env.step_env)
        for t in range(30):
            _, after, _, terminated, _, info = step(jax.random.key(0), state, actions[t], params)
            valid = alive & running
            rows.append(M.record_step(state.vehicles, after.vehicles, controlled, info, valid, 1.0))
            alive, running = alive & ~terminated, running & ~bool(info["done"])
            state = after
        ours = M.summarize(_stack(*rows), 1.0)
        record, _ = record_highway_env_episode(hw, lambda t, obs: int(actions[t]), 30)
        theirs = M.summarize(record, 1.0)
    assert float(ours["mean_speed"]) > 0
    flat_ours, flat_theirs = jax.tree.leaves(ours), jax.tree.leaves(theirs)
    for a, b in zip(flat_ours, flat_theirs, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-9)
