"""Bad input: `make` rejects invalid configs with a message naming the key and what is
allowed; out-of-range actions are IDLE under jit (never NaN) and raise with checked=True."""

import re

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway


def _raises(exc, config, *fragments, env_id="highway-v0"):
    with pytest.raises(exc) as info:
        jaxhighway.make(env_id, config)
    msg = str(info.value)
    for frag in fragments:
        assert frag in msg, f"{exc.__name__} message {msg!r} does not mention {frag!r}"
    return msg


# =========================================================================== ValueError
@pytest.mark.parametrize("env_id", ["highway-v0", "highway-fast-v0"])
def test_defaults_are_valid(env_id):
    env, params = jaxhighway.make(env_id)
    assert env.num_actions == 5 and env.observation_shape == (5, 5)


def test_unknown_env_id():
    _raises(ValueError, None, "highway-v1", "highway-v0", "highway-fast-v0", env_id="highway-v1")


def test_unknown_top_level_key():
    msg = _raises(ValueError, {"lanes_cuont": 3}, "lanes_cuont", "lanes_count", "vehicles_count")
    assert "allowed" in msg


@pytest.mark.parametrize("config,bad,allowed", [
    ({"action": {"type": "DiscreteMetaAction", "speeds": [1, 2]}}, "speeds", "target_speeds"),
    ({"observation": {"type": "Kinematics", "vehicle_count": 5}}, "vehicle_count",
     "vehicles_count"),
    ({"action": {"type": "MultiAgentAction", "action_config": {"type": "DiscreteMetaAction"},
                 "extra": 1}}, "extra", "action_config"),
    ({"action": {"type": "MultiAgentAction",
                 "action_config": {"type": "DiscreteMetaAction", "lateal": False}}},
     "lateal", "lateral"),
    ({"observation": {"type": "MultiAgentObservation", "observation_config": {"type": "Kinematics"},
                      "extra": 1}}, "extra", "observation_config"),
    ({"observation": {"type": "MultiAgentObservation",
                      "observation_config": {"type": "Kinematics", "see_behnd": True}}},
     "see_behnd", "see_behind"),
], ids=["action", "observation", "multi_action", "multi_action_inner", "multi_obs",
        "multi_obs_inner"])  # fmt: skip
def test_unknown_nested_key(config, bad, allowed):
    _raises(ValueError, config, bad, allowed)


@pytest.mark.parametrize("key,value,allowed", [
    ("lanes_count", 0, "[1, 256]"),
    ("lanes_count", -2, "[1, 256]"),
    ("lanes_count", 2.5, "int"),
    ("vehicles_count", -1, "[0, "),
    ("controlled_vehicles", 0, "[1, "),
    ("controlled_vehicles", -1, "[1, "),
    ("simulation_frequency", 0, "> 0"),
    ("simulation_frequency", -15, "> 0"),
    ("policy_frequency", 0, "> 0"),
    ("policy_frequency", -1, "> 0"),
    ("duration", 0, "> 0"),
    ("duration", -40, "> 0"),
])  # fmt: skip
def test_out_of_range_values(key, value, allowed):
    _raises(ValueError, {key: value}, key, allowed, repr(value))


def test_policy_frequency_above_simulation_frequency():
    _raises(ValueError, {"simulation_frequency": 15, "policy_frequency": 20},
            "policy_frequency", "simulation_frequency", "15")  # fmt: skip
    jaxhighway.make("highway-v0", {"simulation_frequency": 15, "policy_frequency": 15})


def test_edge_values_that_are_valid():
    """Boundary values that highway-env accepts must build, reset and (no traffic at all:
    a single vehicle) step; the public jitted `env.step`/`env.reset` compile once for
    many calls with new values."""
    for cfg in ({"lanes_count": 1}, {"controlled_vehicles": 2, "vehicles_count": 1}):
        env, params = jaxhighway.make("highway-fast-v0", cfg)
        obs, state = jax.jit(env.reset_env)(jax.random.key(0), params)
        assert np.isfinite(np.asarray(obs)).all(), cfg
    env, params = jaxhighway.make("highway-fast-v0", {"vehicles_count": 0})
    public = [env._step.func, env._reset.func]  # the jits equal envs share
    before = [fn._cache_size() for fn in public]
    for i in range(3):
        p = params.replace(duration=jnp.asarray(5.0 + i, params.duration.dtype))
        obs, state = env.reset(jax.random.key(i), p)
        for a in range(5):
            obs, state, reward, terminated, truncated, _ = env.step(
                jax.random.key(a), state, jnp.asarray(a, jnp.int32), p
            )
            assert state.vehicles.speed.shape == (1,) and not bool(terminated)
            assert np.isfinite(np.asarray(obs)).all() and (np.asarray(obs)[1:] == 0).all()
    for fn, n in zip(public, before, strict=True):
        assert fn._cache_size() - n <= 1, f"{fn} compiled {fn._cache_size() - n} times"


# =========================================================================== NotImplementedError
def test_unknown_features_name_the_allowed_ones():
    _raises(ValueError, {"observation": {"type": "Kinematics", "features": ["x", "speed"]}},
            "speed", "presence")  # fmt: skip
    inner = {"type": "Kinematics", "features": ["x", "acc"]}
    _raises(ValueError, {"observation": {"type": "MultiAgentObservation",
                                         "observation_config": inner}}, "acc")  # fmt: skip


@pytest.mark.parametrize("config,fragments", [
    ({"observation": {"type": "OccupancyGrid", "absolute": True}}, ["OccupancyGrid", "absolute"]),
    ({"observation": {"type": "KinematicsGoal"}}, ["KinematicsGoal", "Kinematics"]),
], ids=["occupancy", "kinematics_goal"])  # fmt: skip
def test_unsupported_features_and_types(config, fragments):
    _raises(NotImplementedError, config, *fragments)


@pytest.mark.parametrize("env_id", ["merge-v0", "roundabout-v0", "exit-v0", "u-turn-v1"])
@pytest.mark.parametrize("kind", ["ContinuousAction", "DiscreteAction"])
def test_kinematic_action_types_on_road_networks(env_id, kind):
    config = {"action": {"type": kind}, "observation": {"type": "Kinematics"}}
    env, _ = jaxhighway.make(env_id, config)
    assert env.action_shape == ((2,) if kind == "ContinuousAction" else ())
    if kind == "DiscreteAction":
        assert env.num_actions == 9
    # two-way-v0's reward reads an MDP speed index (highway-env raises AttributeError)
    _raises(ValueError, config, kind, "speed_index", env_id="two-way-v0")


# =========================================================================== actions
BAD_ACTIONS = [-1, 5, 7, 100, 2**31 - 1, -(2**31)]


def test_out_of_range_actions_act_as_idle_under_jit():
    b = H.bundle()  # highway-fast-v0, float32; shares test_env's compilation
    params = b.params
    obs, state = b.reset(jax.random.key(0), params)
    key = jax.random.key(1)
    for _ in range(3):  # a few steps in, so that the ego is mid-manoeuvre
        obs, state, *_ = b.step(key, state, jnp.asarray(3, jnp.int32), params)
    idle = b.step(key, state, jnp.asarray(1, jnp.int32), params)
    for a in BAD_ACTIONS:
        out = b.step(key, state, jnp.asarray(a, jnp.int32), params)
        for x, y in zip(jax.tree.leaves(out), jax.tree.leaves(idle), strict=True):
            x = np.asarray(x)
            assert not (np.issubdtype(x.dtype, np.floating) and np.isnan(x).any()), a
            np.testing.assert_array_equal(x, np.asarray(y), err_msg=f"action {a} is not IDLE")


def test_out_of_range_lateral_only_action_is_idle():
    """With lateral=True, longitudinal=False the space has 3 actions: 3, 4 are out of
    range and must act as IDLE (the meta-action kernel, jitted)."""
    from jaxhighway.actions import apply_meta_action

    env, params = jaxhighway.make(
        "highway-fast-v0", {"action": {"type": "DiscreteMetaAction", "longitudinal": False}}
    )
    assert env.num_actions == 3
    obs, state = jax.jit(env.reset_env)(jax.random.key(0), params)
    v = state.vehicles
    v = v.replace(speed=v.speed.at[0].set(27.6), target_lane_index=v.target_lane_index.at[0].set(1))
    act = jax.jit(lambda v, a: apply_meta_action(v, env.controlled, a, params, env.env_config))
    idle = act(v, jnp.asarray([1], jnp.int32))
    assert int(act(v, jnp.asarray([0], jnp.int32)).target_lane_index[0]) == 0  # LANE_LEFT
    for a in (3, 4, -1, 99):
        out = act(v, jnp.asarray([a], jnp.int32))
        for x, y in zip(jax.tree.leaves(out), jax.tree.leaves(idle), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=f"action {a}")


def test_checked_env_raises_on_out_of_range_actions():
    env, params = jaxhighway.make("highway-fast-v0", {"vehicles_count": 3}, checked=True)
    obs, state = env.reset(jax.random.key(0), params)
    out = env.step(jax.random.key(1), state, jnp.asarray(4, jnp.int32), params)  # valid: fine
    assert np.isfinite(np.asarray(out[0])).all()
    for a in (5, -1, 3.7, float("nan")):
        with pytest.raises(ValueError, match=re.escape("ids are integers in [0, 4]")):
            env.step(jax.random.key(1), state, a, params)
    # Inside the caller's jit the check runs in a host callback and still raises.
    with pytest.raises(Exception, match=re.escape("ids are integers in [0, 4]")):
        jax.block_until_ready(jax.jit(env.step)(jax.random.key(1), state, 5, params))


def test_multi_agent_out_of_range_action_is_idle_for_that_agent_only():
    b = H.bundle("highway-v0", H.MULTI_AGENT)  # shares test_env's compilation
    params, step = b.params, b.step
    obs, state = b.reset(jax.random.key(0), params)
    want = step(jax.random.key(1), state, jnp.asarray([3, 1, 0], jnp.int32), params)
    got = step(jax.random.key(1), state, jnp.asarray([3, 9, 0], jnp.int32), params)
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
