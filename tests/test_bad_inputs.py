"""Bad input, everywhere: configs refused in `make` with a `ValueError` naming the key and
what is allowed (before anything is traced); actions refused by checked envs (and by the
adapters) with a message naming the action and the allowed ids, and never giving NaN under
jit; `params.replace` keeping dtypes and shapes. Values highway-env accepts are accepted."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway

NAN, INF = float("nan"), float("inf")
KIN, DMA = "Kinematics", "DiscreteMetaAction"


def obs(**kw):
    return {"observation": {"type": KIN, **kw}}


def act(**kw):
    return {"action": {"type": DMA, **kw}}


# (config, the key the message must name, a fragment of what is allowed)
BAD_CONFIGS = [
    # non-finite numbers
    ({"collision_reward": NAN}, "collision_reward", "finite"),
    ({"collision_reward": -INF}, "collision_reward", "finite"),
    ({"right_lane_reward": INF}, "right_lane_reward", "finite"),
    ({"high_speed_reward": NAN}, "high_speed_reward", "finite"),
    ({"lane_change_reward": NAN}, "lane_change_reward", "finite"),
    ({"ego_spacing": INF}, "ego_spacing", "finite"),
    ({"ego_spacing": NAN}, "ego_spacing", "finite"),
    ({"vehicles_density": INF}, "vehicles_density", "finite"),
    ({"vehicles_density": 0}, "vehicles_density", "> 0"),
    ({"simulation_frequency": INF}, "simulation_frequency", "finite"),
    ({"simulation_frequency": NAN}, "simulation_frequency", "finite"),
    ({"policy_frequency": NAN}, "policy_frequency", "finite"),
    ({"duration": INF}, "duration", "finite"),
    ({"duration": NAN}, "duration", "finite"),
    ({"reward_speed_range": [NAN, 30]}, "reward_speed_range", "finite"),
    ({"reward_speed_range": [20, INF]}, "reward_speed_range", "finite"),
    # wrong types
    ({"reward_speed_range": None}, "reward_speed_range", "[low, high]"),
    ({"reward_speed_range": [20]}, "reward_speed_range", "[low, high]"),
    ({"reward_speed_range": "20,30"}, "reward_speed_range", "[low, high]"),
    ({"reward_speed_range": [25, 25]}, "reward_speed_range", "different"),
    ({"collision_reward": "high"}, "collision_reward", "finite number"),
    ({"collision_reward": None}, "collision_reward", "finite number"),
    ({"collision_reward": True}, "collision_reward", "finite number"),
    ({"duration": "40"}, "duration", "finite number"),
    ({"simulation_frequency": "15"}, "simulation_frequency", "finite number"),
    ({"lanes_count": "4"}, "lanes_count", "int"),
    ({"lanes_count": True}, "lanes_count", "int"),
    ({"lanes_count": 4.0}, "lanes_count", "int"),
    ({"vehicles_count": 2.5}, "vehicles_count", "int"),
    ({"vehicles_count": None}, "vehicles_count", "int"),
    ({"controlled_vehicles": True}, "controlled_vehicles", "int"),
    ({"initial_lane_id": 1.0}, "initial_lane_id", "int"),
    ({"initial_lane_id": 4}, "initial_lane_id", "[-4, 3]"),
    ({"initial_lane_id": -5}, "initial_lane_id", "[-4, 3]"),
    ({"initial_lane_id": True}, "initial_lane_id", "int"),
    # sizes that cannot give a finite simulation
    ({"lanes_count": 10**9}, "lanes_count", "[1, 256]"),
    ({"vehicles_count": 10**9}, "vehicles_count", "int in [0,"),
    ({"simulation_frequency": 1e9}, "simulation_frequency", "frames per env step"),
    # strings used as booleans
    ({"offroad_terminal": "False"}, "offroad_terminal", "True or False"),
    ({"normalize_reward": "yes"}, "normalize_reward", "True or False"),
    ({"offroad_terminal": 2}, "offroad_terminal", "True or False"),
    ({"show_trajectories": "no"}, "show_trajectories", "True or False"),
    ({"manual_control": None}, "manual_control", "True or False"),
    ({"offscreen_rendering": "True"}, "offscreen_rendering", "or None"),
    (obs(normalize="False"), "normalize", "True or False"),
    (obs(clip="off"), "clip", "True or False"),
    (obs(absolute="True"), "absolute", "True or False"),
    (obs(see_behind=None), "see_behind", "True or False"),
    (act(lateral="False"), "lateral", "True or False"),
    # a reward normalisation that divides by zero
    (
        {"collision_reward": 0.5, "high_speed_reward": 0.4, "right_lane_reward": 0.1},
        "collision_reward",
        "differ",
    ),  # fmt: skip
    # render keys
    ({"screen_width": -600}, "screen_width", "int in [1,"),
    ({"screen_height": 150.5}, "screen_height", "int"),
    ({"scaling": 0}, "scaling", "> 0"),
    ({"scaling": NAN}, "scaling", "finite"),
    ({"centering_position": [0.3]}, "centering_position", "two finite numbers"),
    ({"centering_position": [0.3, NAN]}, "centering_position", "two finite numbers"),
    # observation and action dicts
    ({"observation": None}, "observation", "'type'"),
    ({"observation": "Kinematics"}, "observation", "'type'"),
    ({"observation": {"features": ["x"]}}, "observation", "'type'"),
    ({"observation": {"type": "Kinematic"}}, "Kinematic", "Kinematics"),
    (
        {"observation": {"type": "MultiAgentObservation", "observation_config": None}},
        "observation_config",
        "'type'",
    ),  # fmt: skip
    ({"action": None}, "action", "'type'"),
    ({"action": "DiscreteMetaAction"}, "action", "'type'"),
    ({"action": {"type": "DiscreteMetaActions"}}, "DiscreteMetaActions", "DiscreteMetaAction"),
    (
        {"action": {"type": "MultiAgentAction", "action_config": "DiscreteMetaAction"}},
        "action_config",
        "'type'",
    ),  # fmt: skip
    (obs(features="xy"), "features", "list of names"),
    (obs(features=["x", 3]), "features", "unknown feature"),
    (obs(vehicles_count=1), "vehicles_count", "int in [2,"),
    (obs(vehicles_count=5.0), "vehicles_count", "int"),
    (obs(vehicles_count=True), "vehicles_count", "int"),
    (obs(order="random"), "order", "sorted"),
    (obs(features_range=[[-100, 100]]), "features_range", "dict"),
    (obs(features_range={"speed": [0, 1]}), "features_range", "unknown feature"),
    (obs(features_range={"x": [0, NAN]}), "x", "finite"),
    (obs(features_range={"x": [5, 5]}), "x", "different"),
    (act(target_speeds=["a", "b"]), "target_speeds", "finite speeds"),
    (act(target_speeds=[20.0]), "target_speeds", ">= 2"),
    (act(target_speeds=[20.0, NAN, 30.0]), "target_speeds", "finite speeds"),
    (act(target_speeds=[25.0, 20.0, 25.0]), "target_speeds", "first and last differ"),
    (act(target_speeds="20,30"), "target_speeds", "finite speeds"),
    ({"other_vehicles_type": None}, "other_vehicles_type", "LinearVehicle"),
    ({"other_vehicles_mixture": {"IDMVehicle": float("nan")}}, "IDMVehicle", "weight"),
    ({"multi_agent_termination": "first"}, "multi_agent_termination", "agent_0"),
]


@pytest.mark.parametrize("config,key,allowed", BAD_CONFIGS, ids=lambda x: None)
def test_bad_config_is_refused_naming_key_and_allowed_values(config, key, allowed):
    with pytest.raises(ValueError) as info:
        jaxhighway.make("highway-v0", config)
    msg = str(info.value)
    assert key in msg and allowed in msg, f"{config}: {msg!r}"


def test_the_table_is_large():
    assert len(BAD_CONFIGS) >= 60


def test_config_that_is_not_a_dict():
    with pytest.raises(ValueError, match="config must be a dict"):
        jaxhighway.make("highway-v0", [("lanes_count", 3)])


def test_values_highway_env_accepts_are_accepted():
    """What highway-env's own code turns into a valid env: a negative `initial_lane_id`
    (Python list indexing: -1 is the last lane), `target_speeds: None` (its defaults), a
    decreasing target-speed grid, `features: None` or [] (`features or FEATURES`),
    `features_range: {}` (normalised with the default ranges), a reversed
    `features_range` (lmap mirrors), ints 0/1 as booleans."""
    env, _ = jaxhighway.make("highway-v0", {"lanes_count": 3, "initial_lane_id": -1})
    assert env.config["initial_lane_id"] == 2
    env, params = jaxhighway.make("highway-v0", act(target_speeds=None))
    assert params.target_speeds.tolist() == [20.0, 25.0, 30.0]
    jaxhighway.make("highway-v0", act(target_speeds=[30, 25, 20]))
    for features in (None, []):
        env, _ = jaxhighway.make("highway-v0", obs(features=features))
        assert env.observation_shape == (5, 5)
    env, _ = jaxhighway.make("highway-v0", obs(features_range={}))
    env_default, params = jaxhighway.make("highway-v0")
    o1, _ = env.reset(jax.random.key(0), params)
    o2, _ = env_default.reset(jax.random.key(0), params)
    np.testing.assert_array_equal(np.asarray(o1), np.asarray(o2))
    jaxhighway.make("highway-v0", obs(features_range={"x": [100, -100]}))
    env, _ = jaxhighway.make("highway-v0", {"offroad_terminal": 1, "normalize_reward": 0})
    assert env.config["offroad_terminal"] is True and env.config["normalize_reward"] is False


# --------------------------------------------------------------------------- actions
BAD_ACTIONS = [5, -1, 99, 3.7, NAN, INF, -0.5, 2**31 - 1]
BAD_ACTION_SHAPES = [[1, 2], np.ones((2, 1), int), "1", None]


@pytest.fixture(scope="module")
def checked():
    env, params = jaxhighway.make("highway-fast-v0", {"vehicles_count": 3}, checked=True)
    _, state = env.reset(jax.random.key(0), params)
    return env, params, state


@pytest.mark.parametrize("action", BAD_ACTIONS + BAD_ACTION_SHAPES, ids=repr)
def test_checked_env_refuses_bad_action_naming_it(checked, action):
    env, params, state = checked
    with pytest.raises(ValueError) as info:
        env.step(jax.random.key(1), state, action, params)
    msg = str(info.value)
    assert "action" in msg and "[0, 4]" in msg, msg


@pytest.mark.parametrize("action", [np.asarray([4]), np.int64(2), 3.0, True], ids=repr)
def test_checked_env_accepts_integer_actions(checked, action):
    env, params, state = checked
    out = env.step(jax.random.key(1), state, action, params)
    assert np.isfinite(np.asarray(out[0])).all()


def test_checked_env_compiles_one_step_for_every_integer_action_kind():
    env, params = jaxhighway.make("highway-fast-v0", {"vehicles_count": 2}, checked=True)
    _, state = env.reset(jax.random.key(0), params)
    env.step(jax.random.key(1), state, 0, params)
    compiled = env._step.func._cache_size()  # shared by equal envs: count from here
    for action in (np.asarray([4]), np.int64(2), 3.0, True, 1):
        env.step(jax.random.key(1), state, action, params)
    assert env._step.func._cache_size() == compiled


def test_bad_values_act_as_idle_under_jit_never_nan():
    env, params = jaxhighway.make("highway-fast-v0", {"vehicles_count": 3})
    _, state = env.reset(jax.random.key(0), params)
    step = jax.jit(env.step_env)
    idle = step(jax.random.key(1), state, jnp.asarray(1.0), params)
    for a in (3.7, NAN, INF, -INF, -0.5, 5.0):
        out = step(jax.random.key(1), state, jnp.asarray(a), params)
        for x, y in zip(jax.tree.leaves(out), jax.tree.leaves(idle), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=f"action {a}")


def test_wrong_action_shape_names_action_even_unchecked():
    env, params = jaxhighway.make("highway-fast-v0", jaxhighway.multi_agent_config(2, 3))
    _, state = env.reset(jax.random.key(0), params)
    with pytest.raises(ValueError, match=r"action of shape \(3,\).*\(2,\)"):
        env.step(jax.random.key(1), state, jnp.ones(3, int), params)
    with pytest.raises(ValueError, match="action of shape"):
        jax.jit(env.step)(jax.random.key(1), state, jnp.ones((2, 1), int), params)


def test_pettingzoo_refuses_what_gymnasium_refuses():
    pytest.importorskip("pettingzoo")
    from jaxhighway.adapters import JaxHighwayParallelEnv

    env = JaxHighwayParallelEnv("highway-fast-v0", jaxhighway.multi_agent_config(2, 3))
    env.reset(seed=0)
    for bad in (3.7, "1", 5, NAN, [1, 2]):
        with pytest.raises(ValueError, match="action"):
            env.step({"agent_0": bad, "agent_1": 1})
    env.step({"agent_0": np.int64(3), "agent_1": 1.0})  # integral values are fine


# --------------------------------------------------------------------------- params
def test_params_replace_keeps_dtype_and_does_not_retrace():
    env, params = jaxhighway.make("highway-fast-v0", {"vehicles_count": 2})
    _, state = env.reset(jax.random.key(0), params)
    env.step(jax.random.key(0), state, 1, params)
    before = env._step.func._cache_size()
    for duration in (10.0, 12, np.float64(14.5)):
        p = params.replace(duration=duration)
        assert p.duration.dtype == params.duration.dtype
        env.step(jax.random.key(0), state, 1, p)
    assert env._step.func._cache_size() == before
    assert int(params.replace(duration=10.0).max_steps_in_episode) == 10


def test_params_replace_refuses_bad_values():
    _, params = jaxhighway.make("highway-v0")
    with pytest.raises(ValueError, match="target_speeds.*length 3"):
        params.replace(target_speeds=[20.0, 25.0, 30.0, 35.0])
    with pytest.raises(ValueError, match="duration must be finite"):
        params.replace(duration=math.inf)
    with pytest.raises(ValueError, match="lane_change_delay must be finite"):
        params.mobil.replace(lane_change_delay=math.nan)
    with pytest.raises(ValueError, match="delta_range must be"):
        params.idm.replace(delta_range=[4.5, 3.5])
    batched = params.replace(duration=jnp.asarray([10.0, 20.0]))  # a batch for vmap
    assert batched.duration.shape == (2,)


@pytest.mark.parametrize("policy_frequency,duration", [(5, 5), (3, 4), (1, 40), (2, 3.5)])
def test_max_steps_in_episode_is_where_the_env_truncates(policy_frequency, duration):
    """Counted as the env accumulates time (not ceil(duration x frequency), which is one
    short at 5 Hz and 5 s in float32), and settable through `replace`."""
    config = {"policy_frequency": policy_frequency, "duration": duration, "vehicles_count": 0}
    env, params = jaxhighway.make("highway-fast-v0", config)
    for p in (params, params.replace(max_steps_in_episode=7)):
        _, state = env.reset(jax.random.key(0), p)
        steps, truncated = 0, False
        while not truncated:
            _, state, _, _, truncated, _ = env.step(jax.random.key(0), state, 1, p)
            steps += 1
        assert steps == int(p.max_steps_in_episode)
