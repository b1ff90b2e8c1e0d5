"""Tests of algos/tabular_q.py (the batched Q update by hand, training in jit, bad input)
and of examples/danger_space.py's state index on hand-built roads."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway
from algos import tabular_q

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
import danger_space  # noqa: E402


def test_q_update_averages_the_td_errors_of_a_cell():
    q = jnp.array([[0.0, 1.0], [2.0, 4.0], [0.5, 0.0]])
    state = jnp.array([0, 0, 1, 2])
    action = jnp.array([1, 1, 0, 0])
    reward = jnp.array([1.0, 3.0, -1.0, 7.0])
    next_state = jnp.array([1, 2, 1, 0])
    terminated = jnp.array([False, False, True, False])
    valid = jnp.array([True, True, True, False])
    new, count = tabular_q.q_update(q, state, action, reward, next_state, terminated, valid,
                                    lr=0.5, gamma=0.9)  # fmt: skip
    # Cell (0, 1): targets 1 + 0.9 * 4 and 3 + 0.9 * 0.5, TD errors averaged.
    td = ((1 + 0.9 * 4 - 1.0) + (3 + 0.9 * 0.5 - 1.0)) / 2
    expected = np.array(q)
    expected[0, 1] += 0.5 * td
    expected[1, 0] += 0.5 * (-1.0 - 2.0)  # terminated: no bootstrap
    np.testing.assert_allclose(new, expected, rtol=1e-6)  # (2, 0) invalid: unchanged
    np.testing.assert_array_equal(count, [[0, 2], [1, 0], [0, 0]])


def road(xs, lanes, speeds):
    env, params = jaxhighway.make("highway-fast-v0", {"vehicles_count": len(xs) - 1})
    _, state = env.reset(jax.random.key(0), params)
    v = state.vehicles.replace(
        position=jnp.stack([jnp.asarray(xs, jnp.float32), 4.0 * jnp.asarray(lanes, jnp.float32)],
                           axis=-1),
        lane_index=jnp.asarray(lanes, jnp.int32), speed=jnp.asarray(speeds, jnp.float32),
    )  # fmt: skip
    return v


def decode(index):
    speed_bin = index % 3
    rest = index // 3
    return rest // 9, (rest // 3) % 3, rest % 3, speed_bin  # left, same, right, speed


def test_danger_index_on_hand_built_roads():
    # Ego on lane 0 (no left lane) at 25 m/s: a car 12 m ahead (bumpers 7 m apart) on its
    # lane, one alongside on lane 1, nothing relevant on lane 2 (not adjacent).
    v = road([0.0, 12.0, 3.0, 50.0], [0, 0, 1, 2], [25.0, 25.0, 25.0, 20.0])
    assert decode(int(danger_space.danger_index(v, jnp.int32(0), 3))) == (2, 2, 2, 1)
    # Ego on lane 1 at 30 m/s: a slower car 40 m ahead on its lane reached in 35 / 10 s
    # (caution), the left lane's car 100 m ahead and as fast (safe), the right lane empty.
    v = road([0.0, 40.0, 100.0, -60.0], [1, 1, 0, 1], [30.0, 20.0, 30.0, 30.0])
    assert decode(int(danger_space.danger_index(v, jnp.int32(0), 3))) == (0, 1, 0, 2)
    # Ego on the last lane at 20 m/s: no right lane.
    v = road([0.0, 200.0, -200.0, 300.0], [2, 0, 0, 0], [20.0, 20.0, 20.0, 20.0])
    assert decode(int(danger_space.danger_index(v, jnp.int32(0), 3))) == (0, 0, 2, 0)


def test_tabular_q_trains_in_jit_on_the_danger_space():
    env, params = danger_space.make_danger_env("highway-fast-v0", {"vehicles_count": 4,
                                                                  "duration": 5})  # fmt: skip
    assert env.observation_shape == () and env.observation_dtype == jnp.int32
    config = tabular_q.Config(num_envs=8, total_timesteps=8 * 12)
    fns = tabular_q.make_train_fns(config, env, params, danger_space.NUM_STATES)
    state, stats = jax.jit(lambda k: jax.lax.scan(fns.iteration, fns.init(k), None, 12))(
        jax.random.key(0)
    )
    assert int(state.env_steps) == 96 and int(state.visits.sum()) == 96  # one agent, all valid
    assert int(stats["episodes"].sum()) >= 8  # 5-step episodes auto-reset
    assert np.any(np.asarray(state.q) != 0.0) and np.all(np.isfinite(np.asarray(state.q)))
    assert np.all((np.asarray(state.last_obs) >= 0) & (state.last_obs < danger_space.NUM_STATES))


def test_bad_input_is_a_clear_error():
    env, params = jaxhighway.make("highway-fast-v0", {"vehicles_count": 2})
    with pytest.raises(ValueError, match="needs an integer observation"):
        tabular_q.make_train_fns(tabular_q.Config(), env, params, 10)
    with pytest.raises(ValueError, match="num_states=0"):
        tabular_q.make_train_fns(tabular_q.Config(), env, params, 0)
    vector = jaxhighway.with_observation(env, params, lambda s, p: s.vehicles.lane_index)
    with pytest.raises(ValueError, match=r"one state index per agent, shape \(\)"):
        tabular_q.make_train_fns(tabular_q.Config(), vector, params, 10)
    with pytest.raises(ValueError, match="lr=0.0"):
        tabular_q.Config(lr=0.0)
    with pytest.raises(ValueError, match="num_envs=0"):
        tabular_q.Config(num_envs=0)
