"""Tests of algos/ippo.py: jit/vmap training, determinism, GAE, truncation bootstrap,
checkpoints, the training script, and (slow) learning."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import PPO_LEARNING_SETUP, PPO_TINY_SETUP

import jaxhighway
from algos import evaluation, ippo
from algos.event_log import read_scalars

REPO = Path(__file__).resolve().parents[1]
GAMMA, GAE_LAMBDA = 0.9, 0.8

TINY = ippo.Config(**PPO_TINY_SETUP, gamma=GAMMA, gae_lambda=GAE_LAMBDA)


@pytest.fixture(scope="module")
def tiny_train():
    """jit(vmap(train)) over seeds [0, 1], and its output."""
    train = jax.jit(jax.vmap(ippo.make_train(TINY)))
    keys = jax.random.split(jax.random.key(0), 2)
    return train, keys, jax.block_until_ready(train(keys))


def test_train_metrics_are_finite_scalars_per_update(tiny_train):
    _, _, out = tiny_train
    for name, value in out["metrics"].items():
        assert value.shape == (2, 2), name  # (num_seeds, num_updates)
    chex.assert_tree_all_finite(out["metrics"])
    np.testing.assert_array_equal(out["metrics"]["env_steps"], [[16, 32], [16, 32]])


def test_train_is_deterministic_per_seed(tiny_train):
    train, keys, out = tiny_train
    chex.assert_trees_all_equal(out, jax.block_until_ready(train(keys)))


def test_train_different_seeds_differ(tiny_train):
    _, _, out = tiny_train
    rs = out["runner_state"]
    params = jax.tree.leaves(rs.train_state.params)
    assert all(not np.allclose(p[0], p[1]) for p in params)
    assert not np.allclose(rs.env_state.vehicles.position[0], rs.env_state.vehicles.position[1])
    assert not np.allclose(out["metrics"]["total_loss"][0], out["metrics"]["total_loss"][1])


def gae_reference(value, next_value, reward, terminated, cut, gamma, lam):
    """Plain Python loop (CleanRL test_jax_compute_gae.py style)."""
    value, next_value, reward = map(np.asarray, (value, next_value, reward))
    advantages = np.zeros_like(value)
    last = np.zeros_like(value[0])
    for t in reversed(range(len(value))):
        delta = reward[t] + gamma * next_value[t] * (1 - terminated[t]) - value[t]
        last = delta + gamma * lam * (1 - cut[t]) * last
        advantages[t] = last
    return advantages, advantages + value


def test_compute_gae_matches_python_loop():
    k1, k2, k3, k4, k5 = jax.random.split(jax.random.key(3), 5)
    shape = (37, 6)
    value = jax.random.normal(k1, shape)
    next_value = jax.random.normal(k2, shape)
    reward = jax.random.uniform(k3, shape)
    terminated = jax.random.bernoulli(k4, 0.1, shape)
    cut = terminated | jax.random.bernoulli(k5, 0.1, shape)
    got = ippo.compute_gae(value, next_value, reward, terminated, cut, GAMMA, GAE_LAMBDA)
    want = gae_reference(
        value, next_value, reward, np.asarray(terminated), np.asarray(cut), GAMMA, GAE_LAMBDA
    )
    chex.assert_trees_all_close(got, want, atol=1e-5)


def test_compute_gae_truncation_bootstraps_and_termination_does_not():
    # Step 0 truncated (cut, not terminated), step 1 terminated.
    value = jnp.array([[1.0], [2.0], [3.0]])
    next_value = jnp.array([[10.0], [20.0], [30.0]])
    reward = jnp.array([[0.5], [0.5], [0.5]])
    terminated = jnp.array([[False], [True], [False]])
    cut = jnp.array([[True], [True], [False]])
    adv, _ = ippo.compute_gae(value, next_value, reward, terminated, cut, GAMMA, GAE_LAMBDA)
    np.testing.assert_allclose(adv[:2, 0], [0.5 + GAMMA * 10.0 - 1.0, 0.5 - 2.0], rtol=1e-6)


@pytest.mark.slow  # moved out of the default suite (its time budget); run with -m slow
def test_rollout_bootstraps_truncation_from_final_observation():
    fns = ippo.make_train_fns(TINY)
    env, env_params = ippo.make_env(TINY)
    runner_state = jax.jit(fns.init)(jax.random.key(1))
    _, traj = jax.jit(fns.rollout)(runner_state)
    num_agents = env.num_agents
    params = runner_state.train_state.params
    # Replay env 0 without auto-reset to its first episode end: the pre-reset observation.
    state = jax.tree.map(lambda x: x[0], runner_state.env_state)
    step_env = jax.jit(env.step_env)
    actions = np.asarray(traj.action).reshape(TINY.num_steps, TINY.num_envs, num_agents)
    for t in range(TINY.num_steps):
        obs, state, _, terminated, truncated, info = step_env(
            jax.random.key(0), state, actions[t, 0], env_params
        )
        if info["done"]:
            break
    assert info["done"] and np.any(truncated), "expected the episode to end in a truncation"
    final_value = fns.network.apply(params, obs, method=ippo.ActorCritic.value)
    got = traj.next_value[t].reshape(TINY.num_envs, num_agents)[0]
    np.testing.assert_allclose(got, final_value, rtol=1e-5, atol=1e-6)
    # The next stored observation is the reset one, whose value differs.
    reset_value = traj.value[t + 1].reshape(TINY.num_envs, num_agents)[0]
    assert not np.allclose(got, reset_value)
    # Mid-episode transitions bootstrap from the next observation's value.
    not_cut = ~np.asarray(traj.cut[:-1])
    np.testing.assert_allclose(
        np.asarray(traj.next_value[:-1])[not_cut], np.asarray(traj.value[1:])[not_cut], atol=1e-5
    )
    # Truncated actors bootstrap in GAE.
    adv, _ = ippo.compute_gae(
        traj.value, traj.next_value, traj.reward, traj.terminated, traj.cut, GAMMA, GAE_LAMBDA
    )
    trunc = np.asarray(traj.cut & ~traj.terminated)
    expected = traj.reward + GAMMA * traj.next_value - traj.value
    np.testing.assert_allclose(np.asarray(adv)[trunc], np.asarray(expected)[trunc], atol=1e-5)


def test_checkpoint_round_trips_to_same_actions(tiny_train, tmp_path):
    _, _, out = tiny_train
    params = out["runner_state"].train_state.params
    config = dataclasses.replace(TINY, num_seeds=2)
    evaluation.save_checkpoint(tmp_path, config, params)
    loaded_config, loaded = evaluation.load_checkpoint(tmp_path)
    assert loaded_config == config
    chex.assert_trees_all_equal(jax.device_get(params), jax.device_get(loaded))
    env, _ = ippo.make_env(config)
    obs = jax.random.normal(jax.random.key(2), (64, *env.observation_shape[1:]))
    network = ippo.make_network(config, env.num_actions)
    for s in range(2):
        pi, _ = network.apply(jax.tree.map(lambda x, s=s: x[s], params), obs)
        pi_loaded, _ = network.apply(jax.tree.map(lambda x, s=s: x[s], loaded), obs)
        np.testing.assert_array_equal(jnp.argmax(pi.logits, -1), jnp.argmax(pi_loaded.logits, -1))


def test_broken_run_directories_give_clear_errors(tiny_train, tmp_path):
    """A missing directory or file, broken JSON, an invalid config and a truncated
    checkpoint each raise `CheckpointError` naming the file; evaluate.py prints it
    without a traceback."""
    _, _, out = tiny_train
    good = tmp_path / "good"
    evaluation.save_checkpoint(good, dataclasses.replace(TINY, num_seeds=2),
                               out["runner_state"].train_state.params)  # fmt: skip

    def broken(name, edit):
        run = tmp_path / name
        shutil.copytree(good, run)
        edit(run)
        return run

    cases = {
        "does not exist": tmp_path / "nowhere",
        "config.json is missing": broken("no_config", lambda r: (r / "config.json").unlink()),
        "checkpoint.msgpack is missing": broken(
            "no_ckpt", lambda r: (r / "checkpoint.msgpack").unlink()),
        "not valid JSON": broken("bad_json", lambda r: (r / "config.json").write_text("{oops")),
        "not a valid ippo config": broken(
            "bad_field", lambda r: (r / "config.json").write_text('{"algo": "ippo", "x": 1}')),
        "may be truncated": broken(
            "truncated", lambda r: (r / "checkpoint.msgpack").write_bytes(
                (r / "checkpoint.msgpack").read_bytes()[:100])),
    }  # fmt: skip
    for fragment, run in cases.items():
        with pytest.raises(evaluation.CheckpointError, match=fragment):
            evaluation.load_checkpoint(run)
    cmd = [sys.executable, str(REPO / "examples" / "evaluate.py"), "--run-dir",
           str(cases["may be truncated"])]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and "may be truncated" in res.stderr
    assert "Traceback" not in res.stderr, res.stderr


def test_train_script_smoke(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "examples" / "train_ippo.py"), "--run-dir", str(run_dir),
           "--num-envs", "2", "--num-steps", "4", "--total-timesteps", "16",
           "--updates-per-chunk", "1", "--eval-episodes", "2", "--controlled-vehicles", "2",
           "--vehicles-count", "2", "--duration", "5", "--hidden-sizes", "8"]  # fmt: skip
    env = {**os.environ, "XLA_FLAGS": "--xla_backend_optimization_level=0"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "greedy" in proc.stdout and "idle" in proc.stdout
    for name in (
        "checkpoint.msgpack",
        "config.json",
        "learning_curve.png",
        "metrics.csv",
        "rollout.gif",
    ):
        assert (run_dir / name).exists(), name
    (events,) = (run_dir / "tensorboard").glob("events.out.tfevents.*")
    assert "train/episode_return" in {tag for _, tag, _ in read_scalars(events)}
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["train"]["env_steps"] == 16
    assert set(summary["baselines"]) == {"random", "idle"}
    assert {"return", "crash_rate", "speed"} <= set(summary["eval"])


@pytest.mark.slow
def test_ippo_learns_small_config():
    """`PPO_LEARNING_SETUP` (2 agents among 4 IDM vehicles, 3 lanes, 256 envs x 40 updates):
    the greedy policy reaches return 29 / 1% crashes (idle: 19.5 / 49%, random: 10 / 67%)."""
    config = ippo.Config(**PPO_LEARNING_SETUP)
    out = jax.jit(jax.vmap(ippo.make_train(config)))(jax.random.split(jax.random.key(0), 1))
    params = out["runner_state"].train_state.params
    results = evaluation.evaluate_policies(config, params, num_episodes=256, seed=1)
    greedy, idle = results["greedy"], results["idle"]
    assert greedy["return"] > 26.0, results
    assert greedy["return"] > idle["return"] + 5.0, results
    assert greedy["crash_rate"] < 0.1, results


def test_command_line_env_ids_are_jaxhighways():
    import typing

    from algos.common import EnvId

    assert typing.get_args(EnvId) == jaxhighway.ENV_IDS
