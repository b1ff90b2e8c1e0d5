"""Adapters: Gymnasium (check_env, vector env), SB3 VecEnv (a few hundred DQN steps),
PettingZoo (parallel_api_test), and highway-env config compatibility (every key of
highway-env's highway config). JaxMARL: tests/test_jaxmarl_adapter.py; gymnax:
tests/test_gymnax_adapter.py."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import jaxhighway
from jaxhighway.adapters import JaxHighwayEnv

# Small scenes and short episodes: fast compiles, and several resets within a test.
SMALL = {"vehicles_count": 5, "duration": 4}
MULTI = {**jaxhighway.multi_agent_config(3, 5), "duration": 6}
FAST = "highway-fast-v0"


# =========================================================================== Gymnasium
def test_registered_ids_and_lazy_optional_imports():
    for gym_id in ("jaxhighway/highway-v0", "jaxhighway/highway-fast-v0"):
        spec = gym.spec(gym_id)
        assert spec.vector_entry_point is not None
    code = (
        "import sys, jaxhighway, gymnasium; gymnasium.spec('jaxhighway/highway-v0'); "
        "bad = [m for m in ('pettingzoo', 'stable_baselines3', 'torch', 'highway_env') "
        "if m in sys.modules]; assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_gymnasium_check_env_and_highway_env_spaces():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("jaxhighway/highway-fast-v0", config=SMALL)
    assert isinstance(env.unwrapped, JaxHighwayEnv)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # highway-env's Box too
        check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.config["vehicles_count"] == 5
    highway_env = pytest.importorskip("highway_env")
    del highway_env
    ref = gym.make("highway-fast-v0", config=SMALL)
    assert env.observation_space == ref.observation_space
    assert env.observation_space.dtype == np.float32
    assert env.action_space == ref.action_space
    multi = JaxHighwayEnv(FAST, MULTI)
    ref = gym.make("highway-fast-v0", config=MULTI)
    assert multi.observation_space == ref.observation_space
    assert multi.action_space == ref.action_space


def test_gymnasium_seeding_actions_and_episode_end():
    env = JaxHighwayEnv(FAST, SMALL)
    obs0, info = env.reset(seed=3)
    assert obs0.dtype == np.float32 and obs0.shape == (5, 5) and info == {}
    np.testing.assert_array_equal(env.reset(seed=3)[0], obs0)
    assert not np.array_equal(env.reset(seed=4)[0], obs0)
    env.reset(seed=3)
    steps = []
    for a in [1, np.int64(3), np.int32(0), np.array(4)]:
        obs, reward, terminated, truncated, info = env.step(a)
        assert isinstance(reward, float) and isinstance(terminated, bool)
        assert set(info) >= {"speed", "crashed", "action", "rewards"}
        steps.append((obs, reward, terminated, truncated))
        if terminated:
            break
    assert terminated or (truncated and len(steps) == 4)  # duration 4 s at 1 Hz
    env.reset(seed=3)
    for (obs, reward, terminated, truncated), a in zip(steps, [1, 3, 0, 4], strict=False):
        out = env.step(a)
        np.testing.assert_array_equal(out[0], obs)
        assert out[1:4] == (reward, terminated, truncated)
    for bad in (5, -1, 1.5, [1, 2]):
        with pytest.raises(ValueError):
            env.step(bad)


def test_gymnasium_multi_agent_single_env():
    env = JaxHighwayEnv(FAST, MULTI)
    obs, _ = env.reset(seed=0)
    assert isinstance(obs, tuple) and len(obs) == 3 and obs[0].shape == (5, 5)
    obs, reward, terminated, truncated, info = env.step((1, 3, 4))
    assert env.observation_space.contains(obs)
    assert info["agents_rewards"][0] == reward and len(info["agents_terminated"]) == 3


def test_vector_env_same_step_autoreset():
    envs = gym.make_vec("jaxhighway/highway-fast-v0", num_envs=3, config=SMALL)
    assert type(envs).__name__ == "JaxHighwayVectorEnv"
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert envs.single_observation_space == JaxHighwayEnv(FAST, SMALL).observation_space
    assert envs.observation_space.shape == (3, 5, 5) and envs.action_space.shape == (3,)
    obs, _ = envs.reset(seed=[7, 8, 9])
    # Env i starts as the single env with seed i.
    np.testing.assert_array_equal(obs[1], JaxHighwayEnv(FAST, SMALL).reset(seed=8)[0])
    first, _ = envs.reset(seed=0)
    np.testing.assert_array_equal(envs.reset(seed=0)[0], first)
    ended = np.zeros(3, bool)
    for _ in range(4):
        obs, reward, terminated, truncated, infos = envs.step(np.array([1, 3, 4]))
        assert obs.dtype == np.float32 and reward.shape == (3,) and terminated.dtype == bool
        done = terminated | truncated
        assert envs.observation_space.contains(obs)
        if done.any():
            np.testing.assert_array_equal(infos["_final_obs"], done)
            for i in np.flatnonzero(done):
                assert infos["final_obs"][i].shape == (5, 5)
                assert not np.array_equal(infos["final_obs"][i], obs[i])
            assert all(infos["final_obs"][i] is None for i in np.flatnonzero(~done))
        ended |= done
    assert ended.all()  # duration 4: every env has ended (time limit) by step 4
    with pytest.raises(NotImplementedError, match="single-agent"):
        gym.make_vec("jaxhighway/highway-fast-v0", num_envs=2, config=MULTI)


# =========================================================================== SB3
def test_sb3_dqn_trains_on_vec_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import DQN
    from stable_baselines3.common.vec_env import VecMonitor

    from jaxhighway.adapters.sb3 import JaxHighwayVecEnv

    venv = VecMonitor(JaxHighwayVecEnv(FAST, num_envs=3, config=SMALL))
    model = DQN(
        "MlpPolicy", venv, learning_starts=64, buffer_size=1000, batch_size=16,
        policy_kwargs={"net_arch": [32]}, train_freq=4, seed=0, device="cpu",
    )  # fmt: skip
    model.learn(total_timesteps=300)
    assert model.num_timesteps >= 300
    assert len(model.ep_info_buffer) > 0  # episodes ended and were auto-reset
    venv.seed(5)
    obs = venv.reset()
    assert obs.shape == (3, 5, 5) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs[1], JaxHighwayEnv(FAST, SMALL).reset(seed=6)[0])
    action, _ = model.predict(obs, deterministic=True)
    obs, reward, dones, infos = venv.step(action)
    assert reward.shape == (3,) and dones.shape == (3,) and len(infos) == 3


# =========================================================================== PettingZoo
def test_pettingzoo_parallel_api():
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test

    from jaxhighway.adapters.pettingzoo_env import JaxHighwayParallelEnv

    for mode in ("agent_0", "all"):
        env = JaxHighwayParallelEnv(FAST, {**MULTI, "multi_agent_termination": mode})
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            parallel_api_test(env, num_cycles=20)
        assert not [str(w.message) for w in caught if "pettingzoo" in str(w.filename)]
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]
    assert env.observation_space("agent_1").dtype == np.float32
    assert env.action_space("agent_1") == gym.spaces.Discrete(5)


def test_pettingzoo_crashed_agent_is_removed():
    pytest.importorskip("pettingzoo")
    from jaxhighway.adapters.pettingzoo_env import JaxHighwayParallelEnv

    env = JaxHighwayParallelEnv(FAST, MULTI)  # episode ends when agent_0 terminates
    env.reset(seed=0)
    v = env._state.vehicles
    slot = int(env.jax_env.controlled[1])
    env._state = env._state.replace(vehicles=v.replace(crashed=v.crashed.at[slot].set(True)))
    obs, rewards, term, trunc, infos = env.step({a: 1 for a in env.agents})
    assert set(obs) == {"agent_0", "agent_1", "agent_2"}
    assert term["agent_1"] and infos["agent_1"]["crashed"] and not trunc["agent_1"]
    assert env.agents == ["agent_0", "agent_2"]
    obs, *_ = env.step({"agent_0": 3, "agent_2": 4})
    assert set(obs) == {"agent_0", "agent_2"}


# =========================================================================== highway-env config
NON_DEFAULT = {
    "observation": {"type": "KinematicsGoal"},  # parking's goal observation: not yet
    "action": {"type": "ContinuousAction", "dynamical": True},  # BicycleVehicle
    "simulation_frequency": 10,
    "policy_frequency": 2,
    "other_vehicles_type": "highway_env.vehicle.behavior.AggressiveVehicle",
    "screen_width": 800,
    "screen_height": 300,
    "centering_position": [0.5, 0.5],
    "scaling": 7.0,
    "show_trajectories": True,
    "render_agent": False,
    "offscreen_rendering": False,
    "manual_control": True,
    "real_time_rendering": True,
    "neighbour_vehicles_connected_lanes": True,
    "lanes_count": 3,
    "vehicles_count": 10,
    "controlled_vehicles": 2,
    "initial_lane_id": 1,
    "duration": 20,
    "ego_spacing": 1.5,
    "vehicles_density": 1.5,
    "collision_reward": -2,
    "right_lane_reward": 0.2,
    "high_speed_reward": 0.5,
    "lane_change_reward": -0.1,
    "reward_speed_range": [15, 30],
    "normalize_reward": False,
    "offroad_terminal": True,
}
# Keys whose non-default value jaxhighway refuses (NotImplementedError naming the key or
# the requested type); every other key is honoured (render-only keys are kept in
# `env.config`; only jaxhighway.render and the Gymnasium env's render() read them).
REFUSED = {
    "observation": "KinematicsGoal",
    "manual_control": "manual_control",
}


def _highway_env_config(env_id):
    pytest.importorskip("highway_env")
    return gym.make(env_id).unwrapped.config  # resolved, as `env.config` shows it


@pytest.mark.parametrize("env_id", ["highway-v0", "highway-fast-v0"])
def test_every_highway_env_key_has_its_default(env_id):
    ref = _highway_env_config(env_id)
    ours = jaxhighway.make(env_id)[0].config
    assert set(NON_DEFAULT) == set(ref), "NON_DEFAULT must list every highway-env key"
    for key, value in ref.items():
        assert key in ours, key
        if isinstance(value, dict):  # ours also lists the resolved nested defaults
            assert {k: ours[key][k] for k in value} == value, key
        else:
            assert ours[key] == value, (key, ours[key], value)
    assert jaxhighway.make(env_id, {"offscreen_rendering": None})[0].config["offscreen_rendering"]


@pytest.mark.parametrize("key", sorted(NON_DEFAULT))
def test_every_highway_env_key_is_honoured_or_refused(key):
    value = NON_DEFAULT[key]
    if key in REFUSED:
        with pytest.raises(NotImplementedError, match=REFUSED[key]):
            jaxhighway.make("highway-v0", {key: value})
        return
    env, params = jaxhighway.make("highway-v0", {key: value})
    if isinstance(value, dict):  # a type's options, resolved with their defaults
        assert {k: env.config[key][k] for k in value} == value
    else:
        assert env.config[key] == value
    if key == "action":
        assert env.env_config.dynamical
    if key == "other_vehicles_type":  # a traffic model (jaxhighway.behaviors)
        assert env.env_config.mixed_traffic
    if hasattr(params, key):  # dynamic parameter
        np.testing.assert_allclose(np.asarray(getattr(params, key), float), value)
    elif hasattr(env.env_config, key):  # static shape/control-flow setting
        assert getattr(env.env_config, key) == value


def test_gymnasium_env_renders_rgb_frames():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("jaxhighway/highway-fast-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (150, 600, 3) and frame.dtype == np.uint8
    env.step(1)
    assert not np.array_equal(env.render(), frame)  # the camera follows the moving ego
    check_env(env.unwrapped)
    with pytest.raises(NotImplementedError, match="human"):
        JaxHighwayEnv("highway-v0", render_mode="human")
