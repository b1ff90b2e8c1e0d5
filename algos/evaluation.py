"""Evaluation of trained policies (IPPO, DQN/IDQN) against random and idle baselines, and
checkpoint I/O.

Every policy runs the same episodes (same reset keys) without auto-reset, to its end;
checkpoints are `config.json` (the algorithm's name under "algo", plus its config fields)
and `checkpoint.msgpack` (flax serialization).

An algorithm module (`algos.ippo`, `algos.dqn`) provides `NAME`, a frozen dataclass
`Config` (with `resolved_env_id` and `num_agents`), `env_config`, `make_env`,
`make_network` and `greedy_action(network, params, obs)`.
"""

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

import jaxhighway
from algos import a2c, dqn, ippo, mappo
from algos.common import network_for
from jaxhighway import metrics
from jaxhighway.actions import IDLE_ID
from jaxhighway.continuous_actions import discrete_action_table

ALGOS = {ippo.NAME: ippo, mappo.NAME: mappo, a2c.NAME: a2c, dqn.NAME: dqn}

POLICIES = ("greedy", "random", "idle")
EVAL_METRICS = ("return", "crash_rate", "speed", "episode_length")
Config = ippo.Config | mappo.Config | a2c.Config | dqn.Config


def algo_of(config: Config):
    """The algorithm module whose `Config` `config` is (its own class, not a base's)."""
    for module in ALGOS.values():
        if type(config) is module.Config:
            return module
    for module in ALGOS.values():
        if isinstance(config, module.Config):
            return module
    raise TypeError(f"not an algorithm config: {type(config).__name__}")


def make_policy(config: Config) -> Callable[[Any, jax.Array, jax.Array, jax.Array], jax.Array]:
    """`act(network_params, obs, key, policy_id) -> actions` for obs
    (..., obs_vehicles, num_features); `policy_id` indexes `POLICIES` (0 greedy, 1 uniform
    random, 2 always idle: DiscreteMetaAction's IDLE, DiscreteAction's command nearest to
    zero acceleration and steering, ContinuousAction's zero command) and may be traced."""
    algo = algo_of(config)
    env, _ = algo.make_env(config)
    network = network_for(algo, config, env)
    continuous = env.env_config.action_type == "ContinuousAction"

    def act(network_params, obs, key, policy_id):
        greedy = algo.greedy_action(network, network_params, obs)
        if continuous:  # uniform commands in [-1, 1]; idle: no acceleration, no steering
            random = jax.random.uniform(key, greedy.shape, greedy.dtype, -1.0, 1.0)
            idle = jnp.zeros_like(greedy)
        else:
            random = jax.random.randint(key, greedy.shape, 0, env.num_actions, jnp.int32)
            idle = jnp.full(greedy.shape, idle_action(env.env_config), jnp.int32)
        return jnp.select([policy_id == 0, policy_id == 1], [greedy, random], idle)

    return act


def idle_action(env_config) -> int:
    """The "idle" baseline's action id: DiscreteMetaAction's IDLE, or the DiscreteAction
    id whose (acceleration, steering) is nearest to (0, 0)."""
    if env_config.action_type == "DiscreteAction":
        return int(np.argmin(np.abs(discrete_action_table(env_config)).sum(axis=1)))
    return IDLE_ID


def make_evaluate(
    config: Config, num_episodes: int = 256
) -> Callable[[Any, jax.Array, jax.Array], dict[str, jax.Array]]:
    """`evaluate(network_params, key, policy_id) -> metrics` over `num_episodes` parallel
    episodes, each reset from `split(key, num_episodes)` (same key => same initial states
    for every policy) and run to its end without auto-reset.

    `policy_id` indexes `POLICIES`: 0 greedy (argmax of the actor or of Q), 1 uniform
    random, 2 always IDLE. It is a traced int, so one compilation serves all three.

    Metrics: "return" (mean per-agent return), "crash_rate" (fraction of agent-episodes
    with a crash), "speed" (mean over the steps agents were alive) [m/s],
    "episode_length" [steps], "return_per_agent", "crash_rate_per_agent"
    (num_agents,), and "driving": every `jaxhighway.metrics.summarize` metric (completion,
    collision types, acceleration and headway distributions, ...).
    """
    env, env_params = algo_of(config).make_env(config)
    act = make_policy(config)
    period = 1 / env.env_config.policy_frequency

    def evaluate(network_params, key, policy_id):
        def policy(key, obs):
            return act(network_params, obs, key, policy_id)

        record, ret = metrics.rollout(env, env_params, policy, key, num_episodes)
        return episode_metrics(record, ret, period)

    return evaluate


def episode_metrics(record: metrics.DrivingRecord, ret: jax.Array, period: float) -> dict:
    """`make_evaluate`'s metrics of recorded episodes (jaxhighway's or highway-env's).

    Args:
        record: (steps, episodes, num_agents), as `metrics.rollout` returns it.
        ret: (episodes, num_agents) per-agent returns.
        period: env step period [s].
    """
    ended = jnp.any(record.ended, axis=-1)  # (steps, episodes)
    first_end = jnp.where(jnp.any(ended, axis=0), jnp.argmax(ended, axis=0), len(ended) - 1)
    crashed = jnp.any(record.crashed & record.valid, axis=0)  # (episodes, agents)
    return {
        "return": jnp.mean(ret),
        "crash_rate": jnp.mean(crashed),
        "speed": jnp.sum(jnp.where(record.valid, record.speed, 0.0))
        / jnp.maximum(jnp.sum(record.valid), 1),
        "episode_length": jnp.mean(first_end + 1.0),
        "return_per_agent": jnp.mean(ret, axis=0),
        "crash_rate_per_agent": jnp.mean(crashed, axis=0),
        "driving": metrics.summarize(record, period),
    }


def evaluate_policies(
    config: Config, network_params: Any, num_episodes: int = 256, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """Greedy policy of every training seed, and the random and idle baselines, on the same
    `num_episodes` episodes. `network_params` has a leading seed axis.

    Returns:
        {"greedy": {...}, "random": {...}, "idle": {...}}: each holds the scalar metrics
        (greedy: mean over seeds, plus "per_seed" lists) and per-agent lists.
    """
    evaluate = jax.jit(
        make_evaluate(config, num_episodes), compiler_options=jaxhighway.compiler_options()
    )
    key = jax.random.key(seed)
    num_seeds = jax.tree.leaves(network_params)[0].shape[0]
    seed_params = [jax.tree.map(lambda x, i=i: x[i], network_params) for i in range(num_seeds)]
    results = {}
    for policy_id, policy in enumerate(POLICIES):
        runs = [
            jax.device_get(evaluate(params, key, policy_id))
            for params in (seed_params if policy == "greedy" else seed_params[:1])
        ]
        summary = {k: float(np.mean([r[k] for r in runs])) for k in EVAL_METRICS}
        for k in ("return_per_agent", "crash_rate_per_agent"):
            summary[k] = np.mean([r[k] for r in runs], axis=0).round(4).tolist()
        summary["driving"] = jax.tree.map(
            lambda *xs: np.mean(xs, axis=0).round(4).tolist(), *[r["driving"] for r in runs]
        )
        if policy == "greedy":
            summary["per_seed"] = {k: [float(r[k]) for r in runs] for k in EVAL_METRICS}
        summary["episodes"] = num_episodes
        results[policy] = summary
    return results


def highway_env_config(config: Config) -> dict[str, Any]:
    """The highway-env config dict of an algorithm config (`env_config` without jaxhighway's
    own keys). Raises ValueError where highway-env has no equivalent: a traffic mixture or a
    multi-agent termination other than agent 0's crash."""
    cfg = algo_of(config).env_config(config)
    if cfg.pop("multi_agent_termination", "agent_0") != "agent_0":
        raise ValueError(
            "multi_agent_termination: highway-env ends an episode on agent 0's crash only "
            f"('agent_0'), got {config.multi_agent_termination!r}"
        )
    if "other_vehicles_mixture" in cfg:
        raise ValueError("traffic: highway-env has no traffic mixture; pick one class")
    return cfg


def highway_env_rollouts(
    config: Config,
    network_params: Any,
    num_episodes: int,
    seed: int = 0,
    after_reset: Callable[[Any], None] | None = None,
) -> tuple[metrics.DrivingRecord, np.ndarray]:
    """The greedy policy of one trained network (no seed axis) driving `num_episodes`
    episodes of real highway-env (`highway_env_config(config)`, reset seeds seed, seed+1,
    ...), each to its end. `after_reset(env)` may edit an env after each reset. Needs
    highway-env (the test extra).

    Returns:
        (DrivingRecord (steps, num_episodes, num_agents) as `metrics.rollout` records
        jaxhighway's, per-agent returns (num_episodes, num_agents)).
    """
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the ids)

    from parity.driving_metrics import record_highway_env_episode

    env, env_params = algo_of(config).make_env(config)
    act = jax.jit(make_policy(config))
    steps = env.episode_step_bound(env_params)
    hw = gym.make(config.resolved_env_id, config=highway_env_config(config))

    def policy(t, obs):
        a = act(network_params, jnp.asarray(np.stack(obs)), jax.random.key(t), 0)
        return tuple(int(x) for x in np.asarray(a))

    records, returns = [], []
    for episode in range(num_episodes):
        hw.reset(seed=seed + episode)
        if after_reset is not None:
            after_reset(hw)
        record, ret = record_highway_env_episode(hw, policy, steps)
        records.append(record)
        returns.append(ret)
    hw.close()
    return jax.tree.map(lambda *xs: jnp.stack(xs, axis=1), *records), np.stack(returns)


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """Plain-text comparison table of `evaluate_policies` results."""
    lines = [f"{'policy':<8} {'return':>8} {'crash rate':>11} {'speed [m/s]':>12} {'length':>7}"
             f" {'completed':>10} {'|a| > 1.23':>11} {'headway [s]':>12}"]  # fmt: skip
    for policy, r in results.items():
        d = r.get("driving")
        extra = (
            f" {d['completion_rate']:>10.1%} {sum(d['acceleration_histogram'][2:]):>11.1%}"
            f" {d['time_headway']['mean']:>12.2f}"
            if d
            else ""
        )
        lines.append(
            f"{policy:<8} {r['return']:>8.2f} {r['crash_rate']:>11.1%} "
            f"{r['speed']:>12.2f} {r['episode_length']:>7.1f}" + extra
        )
    return "\n".join(lines)


def save_checkpoint(run_dir: str | Path, config: Config, network_params: Any) -> Path:
    """Write `config.json` and `checkpoint.msgpack` (flax serialization) into `run_dir`.
    `network_params` may carry a leading seed axis (num_seeds)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    fields = {"algo": algo_of(config).NAME, **dataclasses.asdict(config)}
    (run_dir / "config.json").write_text(json.dumps(fields, indent=2))
    path = run_dir / "checkpoint.msgpack"
    path.write_bytes(serialization.to_bytes(jax.device_get(network_params)))
    return path


class CheckpointError(ValueError):
    """A run directory that cannot be loaded; the message says which file and why."""


def load_checkpoint(run_dir: str | Path) -> tuple[Config, Any]:
    """Inverse of `save_checkpoint`: (config, network params with a leading seed axis).
    A config.json without "algo" is an IPPO run (written before DQN existed).

    Raises:
        CheckpointError: a missing directory or file, a config.json that is not a valid
            config of a known algorithm, or a checkpoint that does not match it (truncated,
            or from another network shape).
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise CheckpointError(f"run directory {str(run_dir)!r} does not exist")
    config_file, checkpoint_file = run_dir / "config.json", run_dir / "checkpoint.msgpack"
    for f in (config_file, checkpoint_file):
        if not f.is_file():
            raise CheckpointError(
                f"{f} is missing: a run directory written by examples/train_ippo.py or "
                "examples/train_dqn.py holds config.json and checkpoint.msgpack"
            )
    try:
        fields = json.loads(config_file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"{config_file} is not valid JSON: {e}") from None
    if not isinstance(fields, dict):
        raise CheckpointError(f"{config_file} must hold a JSON object, got {type(fields).__name__}")
    name = fields.pop("algo", ippo.NAME)
    if name not in ALGOS:
        raise CheckpointError(f"{config_file}: unknown algo {name!r}; allowed: {list(ALGOS)}")
    algo = ALGOS[name]
    try:
        fields["hidden_sizes"] = tuple(fields["hidden_sizes"])
        config = algo.Config(**fields)
        env, _ = algo.make_env(config)
    except (KeyError, TypeError, ValueError, NotImplementedError) as e:
        raise CheckpointError(f"{config_file} is not a valid {name} config: {e}") from None
    network = network_for(algo, config, env)
    inputs = getattr(algo, "init_inputs", ippo.init_inputs)(env)  # DQN: the observation
    keys = jax.random.split(jax.random.key(0), config.num_seeds)
    template = jax.vmap(lambda k: network.init(k, *inputs))(keys)
    try:
        params = serialization.from_bytes(template, checkpoint_file.read_bytes())
    except Exception as e:  # msgpack and flax raise several types for a bad file
        raise CheckpointError(
            f"{checkpoint_file} does not hold this run's network ({type(e).__name__}: {e}); "
            "it may be truncated or from another run"
        ) from None
    return config, params
