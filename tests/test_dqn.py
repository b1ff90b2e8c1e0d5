"""Tests of algos/dqn.py: jit/vmap training, determinism, seeds, TD targets through truncation
and termination, IDQN masking, checkpoints, the training script, and (slow) learning."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from algos import dqn, evaluation, replay
from algos.event_log import read_scalars

REPO = Path(__file__).resolve().parents[1]

# 3 controlled vehicles, 2 envs, 3-step episodes: 24 iterations, learning from iteration 4.
TINY = dqn.Config(
    controlled_vehicles=3,
    vehicles_count=3,
    lanes_count=3,
    duration=3,
    num_envs=2,
    total_timesteps=48,
    buffer_size=64,
    learning_starts=16,
    batch_size=8,
    target_update_interval=4,
    hidden_sizes=(16,),
)


@pytest.fixture(scope="module")
def tiny_train():
    """jit(vmap(train)) over seeds [0, 1], and its output."""
    train = jax.jit(jax.vmap(dqn.make_train(TINY)))
    keys = jax.random.split(jax.random.key(0), 2)
    return train, keys, jax.block_until_ready(train(keys))


def test_train_metrics_per_iteration(tiny_train):
    _, _, out = tiny_train
    metrics = out["metrics"]
    for name, value in metrics.items():
        assert value.shape == (2, 24), name  # (num_seeds, num_iterations)
    np.testing.assert_array_equal(metrics["env_steps"][0], 2 * np.arange(1, 25))
    # 6 agent transitions per iteration; learning starts once 16 are stored (iteration 3).
    learned = ~np.isnan(metrics["loss"])
    np.testing.assert_array_equal(learned[0], np.arange(24) >= 2)
    assert np.all(np.isfinite(metrics["loss"][learned]))
    assert np.all(np.diff(metrics["epsilon"][0]) <= 0)
    assert out["runner_state"].train_state.gradient_steps.tolist() == [22, 22]


def test_train_is_deterministic_per_seed(tiny_train):
    train, keys, out = tiny_train
    chex.assert_trees_all_equal(out, jax.block_until_ready(train(keys)))


def test_train_different_seeds_differ(tiny_train):
    _, _, out = tiny_train
    rs = out["runner_state"]
    for p in jax.tree.leaves(rs.train_state.params):
        assert not np.allclose(p[0], p[1])
    assert not np.allclose(rs.env_state.vehicles.position[0], rs.env_state.vehicles.position[1])
    assert not np.array_equal(rs.replay.action[0], rs.replay.action[1])


def test_target_network_updates_every_interval(tiny_train):
    _, _, out = tiny_train
    ts = out["runner_state"].train_state
    # 22 gradient steps, interval 4: the target was last copied at step 20, so it differs
    # from the online network (2 Adam steps later) but is a copy of a past online network.
    for p, t in zip(jax.tree.leaves(ts.params), jax.tree.leaves(ts.target_params), strict=True):
        assert not np.allclose(p, t)


def test_td_targets_bootstrap_on_truncation_not_termination():
    q_target = jnp.array([[1.0, 5.0], [2.0, 0.5], [3.0, 4.0]])
    q_online = jnp.array([[9.0, 0.0], [0.0, 9.0], [0.0, 1.0]])
    reward = jnp.array([0.5, 0.25, 1.0])
    terminated = jnp.array([False, False, True])
    double = dqn.td_targets(q_target, q_online, reward, terminated, 0.9, double_dqn=True)
    # Double DQN: a* from the online network, valued by the target network.
    np.testing.assert_allclose(double, [0.5 + 0.9 * 1.0, 0.25 + 0.9 * 0.5, 1.0])
    plain = dqn.td_targets(q_target, q_online, reward, terminated, 0.9, double_dqn=False)
    np.testing.assert_allclose(plain, [0.5 + 0.9 * 5.0, 0.25 + 0.9 * 2.0, 1.0])


def _iterate_once(config, edit_env_state):
    """Init, edit the env state, run one iteration; return (before, after) runner states."""
    fns = dqn.make_train_fns(config)
    rs = fns.init(jax.random.key(3))
    rs = rs._replace(env_state=edit_env_state(rs.env_state))
    after, _ = jax.jit(fns.iteration)(rs)
    return rs, after


@pytest.mark.slow  # moved out of the default suite (its time budget); run with -m slow
def test_truncated_transition_stores_the_pre_reset_next_obs():
    """At the time limit the env auto-resets; the stored next_obs must be the last
    observation of the finished episode, not the new episode's first one."""
    config = dataclasses.replace(TINY, learning_starts=64, buffer_size=64)
    env, env_params = dqn.make_env(config)
    before, after = _iterate_once(
        config, lambda s: s.replace(time=jnp.full_like(s.time, float(env_params.duration) - 1))
    )
    stored = replay.step_items(after.replay, 0)
    actions = stored.action.reshape(2, 3)
    expected_next, *_ = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
        jax.random.split(jax.random.key(0), 2), before.env_state, actions, env_params
    )
    # Position features of the true next observation (traffic keys only change IDM noise).
    np.testing.assert_allclose(
        stored.next_obs.reshape(2, 3, *stored.next_obs.shape[1:])[..., 1:3],
        np.asarray(expected_next)[..., 1:3],
        atol=1e-5,
    )
    assert not np.allclose(stored.next_obs, after.last_obs.reshape(stored.next_obs.shape))
    crashed = np.asarray(stored.terminated)
    assert np.all(after.ep_length == 0)  # every episode ended and reset
    # Not crashed -> truncated -> bootstraps (terminated False).
    assert not np.all(crashed)


@pytest.mark.slow  # moved out of the default suite (its time budget); run with -m slow
def test_crashed_agent_is_terminal_then_masked():
    """Agent 1 of env 0 starts crashed: its first transition is terminal (no bootstrap);
    after it, the agent is dead for the rest of the episode and its transitions are
    invalid, while the others stay valid."""
    config = dataclasses.replace(TINY, learning_starts=64, buffer_size=64)
    env, _ = dqn.make_env(config)
    slot = int(env.controlled[1])

    def crash(s):
        crashed = s.vehicles.crashed.at[0, slot].set(True)
        return s.replace(vehicles=s.vehicles.replace(crashed=crashed))

    _, after = _iterate_once(config, crash)
    stored = replay.step_items(after.replay, 0)
    assert bool(stored.terminated[1]) and bool(stored.valid[1])
    assert not bool(after.alive[0, 1]) and bool(after.alive[0, 0])
    fns = dqn.make_train_fns(config)
    after2, _ = jax.jit(fns.iteration)(after)
    stored2 = replay.step_items(after2.replay, 1)
    np.testing.assert_array_equal(stored2.valid, [True, False, True, True, True, True])


def test_bad_config_raises_value_error_naming_the_key():
    # batch_size 3: not a multiple of num_envs=2 (each env's replay gives an equal share)
    for field, value in [("num_envs", 0), ("tau", 0.0), ("gamma", 1.5), ("batch_size", 0),
                         ("exploration_final_eps", -0.1), ("buffer_size", 4),
                         ("batch_size", 3)]:  # fmt: skip
        with pytest.raises(ValueError, match=field):
            dqn.make_train_fns(dataclasses.replace(TINY, **{field: value}))
    with pytest.raises(ValueError, match="learning_starts"):
        dqn.make_train_fns(dataclasses.replace(TINY, learning_starts=100))


def test_checkpoint_round_trips_to_same_actions(tiny_train, tmp_path):
    _, _, out = tiny_train
    params = out["runner_state"].train_state.params
    config = dataclasses.replace(TINY, num_seeds=2)
    evaluation.save_checkpoint(tmp_path, config, params)
    assert json.loads((tmp_path / "config.json").read_text())["algo"] == "dqn"
    loaded_config, loaded = evaluation.load_checkpoint(tmp_path)
    assert loaded_config == config
    chex.assert_trees_all_equal(jax.device_get(params), jax.device_get(loaded))
    env, _ = dqn.make_env(config)
    obs = jax.random.normal(jax.random.key(2), (64, *env.observation_shape[1:]))
    act = evaluation.make_policy(config)
    for s in range(2):
        p, q = (jax.tree.map(lambda x, s=s: x[s], t) for t in (params, loaded))
        key = jax.random.key(0)
        np.testing.assert_array_equal(act(p, obs, key, 0), act(q, obs, key, 0))


# The default suite's time budget: train_ippo.py's smoke covers the scripts' shared run
# directory, logging and evaluation; DQN's training itself is tested above.
@pytest.mark.slow
def test_train_script_smoke(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "examples" / "train_dqn.py"), "--run-dir", str(run_dir),
           "--num-envs", "2", "--total-timesteps", "16", "--num-chunks", "2",
           "--learning-starts", "8", "--batch-size", "4", "--buffer-size", "32",
           "--eval-episodes", "2", "--vehicles-count", "2", "--duration", "5",
           "--hidden-sizes", "8"]  # fmt: skip
    env = {**os.environ, "XLA_FLAGS": "--xla_backend_optimization_level=0"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "greedy" in proc.stdout and "idle" in proc.stdout
    for name in (
        "checkpoint.msgpack",
        "config.json",
        "learning_curve.png",
        "progress.csv",
        "rollout.gif",
    ):
        assert (run_dir / name).exists(), name
    (events,) = (run_dir / "tensorboard").glob("events.out.tfevents.*")
    assert "train/episode_return" in {tag for _, tag, _ in read_scalars(events)}
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["algo"] == "dqn" and summary["train"]["env_steps"] == 16
    assert set(summary["baselines"]) == {"random", "idle"}
    assert {"return", "crash_rate", "speed"} <= set(summary["eval"])


@pytest.mark.slow
def test_dqn_learns_highway_fast():
    """The default config on highway-fast-v0 (20 IDM vehicles) for 640k env steps (~2-3 min
    on 2 CPUs): the greedy Q-policy clearly beats idle (return ~11, crashes ~95%)."""
    config = dqn.Config(total_timesteps=640_000)
    out = jax.jit(jax.vmap(dqn.make_train(config)))(jax.random.split(jax.random.key(0), 1))
    params = out["runner_state"].train_state.params
    results = evaluation.evaluate_policies(config, params, num_episodes=256, seed=1)
    greedy, idle = results["greedy"], results["idle"]
    assert greedy["return"] > idle["return"] + 5.0, results
    assert greedy["crash_rate"] < idle["crash_rate"] - 0.3, results


def test_nature_cnn_trains_on_grayscale_frames_kept_uint8():
    """network='nature_cnn' on GrayscaleObservation (4 stacked 128 x 64 frames): the
    frames stay uint8 in the replay and are scaled in the network; a replay too large for
    memory is refused before compiling."""
    config = dataclasses.replace(TINY, controlled_vehicles=1, observation="GrayscaleObservation",
                                 network="nature_cnn", hidden_sizes=(32,))  # fmt: skip
    out = jax.jit(dqn.make_train(config))(jax.random.key(0))
    params = out["runner_state"].train_state.params["params"]
    assert params["Conv_0"]["kernel"].shape == (8, 8, 4, 32)  # 4 frames in
    assert np.isfinite(np.asarray(out["metrics"]["loss"])[-1])
    replay = out["runner_state"].replay
    assert replay.obs.dtype == jnp.uint8 and replay.obs.shape[-3:] == (4, 128, 64)
    with pytest.raises(ValueError, match="buffer_size=1000000"):
        dqn.make_train_fns(dataclasses.replace(config, buffer_size=1_000_000))


@pytest.mark.slow  # the default suite's time budget: the grayscale CNN test runs
def test_cnn_q_network_trains_on_occupancy_grids():
    """network='cnn' on OccupancyGrid (features, x, y): convolutions over the grid, the
    whole loop in jit; an observation without three axes is refused before compiling."""
    config = dataclasses.replace(TINY, observation="OccupancyGrid", network="cnn")
    out = jax.jit(dqn.make_train(config))(jax.random.key(0))
    params = out["runner_state"].train_state.params["params"]
    assert params["Conv_0"]["kernel"].shape == (3, 3, 4, 32)  # presence, vx, vy, on_road
    assert np.isfinite(np.asarray(out["metrics"]["loss"])[-1])
    obs = out["runner_state"].last_obs  # (envs, agents, features, x, y)
    assert obs.shape == (2, 3, 4, 11, 11)
    with pytest.raises(ValueError, match="network='cnn' needs an image-like observation"):
        dqn.make_train_fns(dataclasses.replace(TINY, network="cnn"))
