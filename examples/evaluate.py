"""Reload a checkpoint written by examples/train_ippo.py or examples/train_dqn.py and
evaluate it.

Default mode: jaxhighway, greedy policy of every saved seed plus the random and idle
baselines on the same `--episodes` episodes (about 30 s on a 2-core CPU, mostly compile).
`--highway-env` mode: the same policies drive highway-env 1.12.1 itself (NumPy dynamics);
each step the highway-env state is read through `parity.state_from_highway_env` and the policy sees
jaxhighway's observation of it. Slower (highway-env steps in Python): 16 episodes per policy
by default, about 1 minute (64 episodes: about 3.5 minutes).

    python examples/evaluate.py --run-dir runs/ippo_...
    python examples/evaluate.py --run-dir runs/ippo_... --highway-env --episodes 16
"""

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from algos import evaluation  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Args:
    run_dir: str
    """Folder holding config.json and checkpoint.msgpack."""
    episodes: int | None = None
    """Episodes per policy (default: 512, or 16 with --highway-env)."""
    seed: int = 10_000
    """Seed of the evaluation episodes (the training scripts' eval uses 10000 too)."""
    highway_env: bool = False
    """Run the episodes in highway-env itself (needs the `test` extra) instead of jaxhighway."""
    seed_index: int = 0
    """With --highway-env: which training seed's policy to run."""


def evaluate_in_highway_env(config: evaluation.Config, params, episodes: int, seed: int) -> dict:
    """Greedy/random/idle episodes in highway-env; per-agent metrics as in
    `evaluation.make_evaluate`.

    Per-agent rewards are jaxhighway's per-agent formula on the translated state (highway-env
    rewards agent 0 only); `obs_max_abs_diff` compares highway-env's own observation with
    jaxhighway's observation of the same state.
    """
    import gymnasium as gym
    import highway_env  # noqa: F401

    import parity
    from jaxhighway.rewards import combine_rewards, reward_components

    if config.multi_agent_termination != "agent_0":
        raise ValueError("highway-env ends episodes on agent 0 only; retrain with agent_0")
    algo = evaluation.algo_of(config)
    env, env_params = algo.make_env(config)
    act_fn = evaluation.make_policy(config)
    hw_config = algo.env_config(config)
    del hw_config["multi_agent_termination"]  # jaxhighway-only key
    lanes_count = env.env_config.lanes_count

    @jax.jit
    def act(state, policy_id, key):
        obs = env.observe(state)
        return obs, act_fn(params, obs, key, policy_id)

    @jax.jit
    def agent_rewards(state):
        components = reward_components(state.vehicles, env.controlled, env_params, lanes_count)
        return combine_rewards(components, env_params)

    results = {}
    for policy_id, policy in enumerate(evaluation.POLICIES):
        hw = gym.make(config.resolved_env_id, config=hw_config)
        key = jax.random.key(seed)
        rets, crashes, speeds, lengths, obs_diff = [], [], [], [], 0.0
        for ep in range(episodes):
            hw_obs, _ = hw.reset(seed=seed + ep)
            state = parity.state_from_highway_env(hw)
            ret = np.zeros(env.num_agents)
            crashed = np.zeros(env.num_agents, bool)
            alive = np.ones(env.num_agents, bool)
            done, length = False, 0
            while not done:
                key, _key = jax.random.split(key)
                obs, action = act(state, policy_id, _key)
                # Agents still driving only: a crashed agent's observation can differ by a
                # whole row where a follower queued at exactly 2 vehicle lengths behind is
                # in or out of view on a float32 rounding (parity/DIVERGENCES.md).
                diff = np.abs(np.stack(hw_obs) - np.asarray(obs))[alive]
                obs_diff = max(obs_diff, float(diff.max()))
                hw_obs, _, terminated, truncated, _ = hw.step(tuple(int(a) for a in action))
                state = parity.state_from_highway_env(hw)
                vehicles = hw.unwrapped.controlled_vehicles
                # Count each agent while it had not crashed before this step (as in training).
                ret += np.asarray(agent_rewards(state)) * alive
                speeds.extend(np.array([v.speed for v in vehicles])[alive])
                crashed |= np.array([v.crashed for v in vehicles]) & alive
                alive &= ~crashed
                length += 1
                done = terminated or truncated
            rets.append(ret)
            crashes.append(crashed)
            lengths.append(length)
        rets, crashes = np.array(rets), np.array(crashes)
        results[policy] = {
            "return": float(rets.mean()),
            "crash_rate": float(crashes.mean()),
            "speed": float(np.mean(speeds)),
            "episode_length": float(np.mean(lengths)),
            "return_per_agent": rets.mean(0).round(4).tolist(),
            "crash_rate_per_agent": crashes.mean(0).round(4).tolist(),
            "episodes": episodes,
            "obs_max_abs_diff": obs_diff,
        }
        hw.close()
    return results


def main():
    args = tyro.cli(Args)
    try:
        config, params = evaluation.load_checkpoint(args.run_dir)
    except evaluation.CheckpointError as e:
        sys.exit(f"evaluate.py: {e}")
    t0 = time.perf_counter()
    if args.highway_env:
        episodes = args.episodes or 16
        seed_params = jax.tree.map(lambda x: x[args.seed_index], params)
        results = evaluate_in_highway_env(config, seed_params, episodes, args.seed)
        out_name = "eval_highway_env.json"
    else:
        episodes = args.episodes or 512
        results = evaluation.evaluate_policies(config, params, episodes, args.seed)
        out_name = "eval.json"
    (Path(args.run_dir) / out_name).write_text(json.dumps(results, indent=2))
    where = "highway-env" if args.highway_env else "jaxhighway"
    elapsed = time.perf_counter() - t0
    print(f"{where}, {episodes} episodes per policy, per-agent metrics ({elapsed:.0f} s):")
    print(evaluation.format_table(results))
    if args.highway_env:
        diff = max(r["obs_max_abs_diff"] for r in results.values())  # agents not crashed
        print(f"max |highway-env obs - jaxhighway obs of the same state|: {diff:.2e}")


if __name__ == "__main__":
    main()
