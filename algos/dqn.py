"""DQN, and independent DQN (IDQN) with parameters shared by all agents, for jaxhighway.

Origin: PureJaxRL `purejaxrl/dqn.py` (the whole loop in `jit`, flashbax replay buffer) and
CleanRL `dqn_jax.py` / Stable-Baselines3 `DQN` (hyperparameter names and defaults); Mnih et
al. 2015 (DQN), van Hasselt et al. 2016 (Double DQN); IDQN after Tan 1993 / Tampuu et al.
2017.

Differences from PureJaxRL:
- Each training seed has its own key all the way down (no constant key overwritten inside
  `train`), so `jax.vmap(make_train(config))(split(key, n))` trains n different runs.
- The replay buffer (`algos.replay`) holds explicit transitions `(obs, action, reward,
  next_obs, terminated, valid)` per env, with `next_obs = info["final_observation"]`, the
  true next observation before any auto-reset, and a minibatch takes `batch_size /
  num_envs` transitions of every env (a stratified uniform draw; flashbax's item buffer
  before). With one key per env for exploration and sampling, and the loss a global sum
  over a global count, training is data-parallel over devices (`algos.parallel`) with the
  same updates on any device count. Targets bootstrap through truncation (time limit, or
  the episode ending because agent 0 crashed) and not through termination:
  `y = r + gamma * (1 - terminated) * Q_target(next_obs, a*)`.
- Multi-agent (IDQN): every controlled vehicle is an independent learner, and they share
  one Q-network (parameter sharing), so an env step adds `num_envs * num_agents`
  transitions. A transition of an agent that had already crashed earlier in the episode
  (its vehicle lingers while the others drive on) has `valid = False`; it is stored (the
  buffer needs fixed shapes) but weighted 0 in the loss and in every statistic.
- `gradient_steps` updates per env step of the `num_envs` batch; the replay ratio
  (gradient samples per stored transition) is `gradient_steps * batch_size /
  (num_envs * num_agents)`.
- Metrics are per-iteration sums (episodes, returns, crashes, ...), reduced on the host.
"""

import dataclasses
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import tyro
from flax.training.train_state import TrainState

import jaxhighway
from algos import parallel, replay
from algos.common import EnvId, RunConfig, env_config, make_env, track_episodes  # noqa: F401
from algos.networks import QNetwork
from jaxhighway.config import resolve_config

NAME = "dqn"


@dataclasses.dataclass(frozen=True)
class Config(RunConfig):
    """DQN on highway-fast-v0 (single agent), or IDQN on the multi-agent highway."""

    env_id: EnvId | None = None
    """jaxhighway env id (None: highway-fast-v0, or highway-v0 with --multi-agent)."""
    multi_agent: bool = False
    """IDQN on the 3-controlled-vehicle setup (3 among 10 IDM vehicles, as train_ippo.py)."""
    controlled_vehicles: int | None = None
    """Controlled vehicles (agents) sharing the Q-network (None: 1, or 3 with --multi-agent)."""
    vehicles_count: int | None = None
    """Uncontrolled IDM/MOBIL vehicles (None: the env id's default, or 10 with
    --multi-agent)."""

    # DQN
    num_envs: int = 32
    """Parallel environments stepped together (each holds `controlled_vehicles` agents)."""
    total_timesteps: int = 960_000
    """Total env steps (summed over envs)."""
    buffer_size: int = 200_000
    """Replay buffer capacity [transitions] (agent transitions in IDQN; rounded up to a
    multiple of num_envs * controlled_vehicles)."""
    learning_starts: int = 2_000
    """Transitions in the buffer before the first gradient step."""
    batch_size: int = 128
    """Transitions per gradient step (a multiple of num_envs: an equal share from each
    env's replay)."""
    gradient_steps: int = 1
    """Gradient steps per batched env step (of `num_envs` envs)."""
    lr: float = 5e-4
    """Adam learning rate."""
    gamma: float = 0.95
    """Discount factor. With highway-env's 0.8 a crash costs little (the greedy policy
    crashed in 45% of episodes after 640k steps, vs 11% with 0.95)."""
    target_update_interval: int = 500
    """Gradient steps between target-network updates."""
    tau: float = 1.0
    """Target update rate: 1.0 copies the online network (hard update), < 1 is Polyak."""
    double_dqn: bool = True
    """Double DQN targets: the online network picks a*, the target network values it."""
    exploration_initial_eps: float = 1.0
    """Initial epsilon of the epsilon-greedy policy."""
    exploration_final_eps: float = 0.05
    """Final epsilon."""
    exploration_fraction: float = 0.3
    """Fraction of training over which epsilon decays linearly."""
    max_grad_norm: float = 10.0
    """Global gradient-norm clip."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the Q-network (after the convolutions with network='cnn')."""
    network: Literal["mlp", "cnn", "nature_cnn"] = "mlp"
    """An MLP on the flattened observation, or convolutions first for image-like
    observations of three axes, channels first: "cnn" for small grids (OccupancyGrid's
    (features, x, y); TimeToCollision's (speeds, lanes, time)), two 3 x 3 convolutions (32
    and 64 channels, the second with stride 2); "nature_cnn" for frames
    (GrayscaleObservation's (stack, width, height)), the Nature DQN's three (SB3's
    CnnPolicy); then the MLP."""

    @property
    def resolved_env_id(self) -> str:
        if self.env_id is not None:
            return self.env_id
        return "highway-v0" if self.multi_agent else "highway-fast-v0"

    @property
    def num_agents(self) -> int:
        if self.controlled_vehicles is not None:
            return self.controlled_vehicles
        return 3 if self.multi_agent else 1

    @property
    def num_vehicles(self) -> int:
        if self.vehicles_count is not None:
            return self.vehicles_count
        if self.multi_agent:
            return None  # 10 on the highway (`common.vehicles_count`)
        return resolve_config(self.resolved_env_id).get("vehicles_count")


def make_network(config: Config, num_actions: int, obs_ndim: int = 2) -> QNetwork:
    """The Q-network of `config` for `num_actions` actions on an observation of `obs_ndim`
    axes.

    Raises:
        ValueError: network='cnn' on an observation that has not three axes.
    """
    if config.network != "mlp" and obs_ndim != 3:
        raise ValueError(
            f"network={config.network!r} needs an image-like observation of 3 axes, channels "
            f"first (OccupancyGrid, TimeToCollision, GrayscaleObservation); this one has "
            f"{obs_ndim} (use network='mlp')"
        )
    return QNetwork(num_actions, tuple(config.hidden_sizes), obs_ndim, config.network)


def greedy_action(network: QNetwork, params: Any, obs: jax.Array) -> jax.Array:
    """argmax_a Q(obs, a): (..., obs_vehicles, num_features) -> (...) int32."""
    return jnp.argmax(network.apply(params, obs), axis=-1).astype(jnp.int32)


class Transition(NamedTuple):
    """One agent transition, as stored in the replay buffer."""

    obs: jax.Array  # (obs_vehicles, num_features)
    action: jax.Array  # () int32
    reward: jax.Array  # () float32
    next_obs: jax.Array  # (obs_vehicles, num_features), pre-auto-reset
    terminated: jax.Array  # () bool: no bootstrap
    valid: jax.Array  # () bool: the agent had not terminated before this step


class DQNTrainState(TrainState):
    target_params: Any
    gradient_steps: jax.Array  # () int32, gradient steps taken


class RunnerState(NamedTuple):
    # The fields with an env axis, split over devices (`algos.parallel.specs`).
    ENV_FIELDS = ("replay", "env_state", "last_obs", "alive", "ep_return", "ep_crashed",
                  "ep_length")  # fmt: skip

    train_state: DQNTrainState
    replay: Any  # Transition, leaves (num_envs, capacity, num_agents, ...) (`algos.replay`)
    env_state: Any  # jaxhighway.EnvState, batched over num_envs
    last_obs: jax.Array  # (num_envs, num_agents, obs_vehicles, num_features)
    alive: jax.Array  # (num_envs, num_agents) not yet terminated in this episode
    ep_return: jax.Array  # (num_envs, num_agents)
    ep_crashed: jax.Array  # (num_envs, num_agents)
    ep_length: jax.Array  # (num_envs,)
    env_steps: jax.Array  # () int32
    rng: jax.Array


def td_targets(
    q_next_target: jax.Array,
    q_next_online: jax.Array,
    reward: jax.Array,
    terminated: jax.Array,
    gamma: float,
    double_dqn: bool,
) -> jax.Array:
    """y = r + gamma * (1 - terminated) * Q_target(s', a*).

    a* = argmax Q_online(s') (Double DQN) or argmax Q_target(s') (DQN).

    Args:
        q_next_target, q_next_online: (B, num_actions) Q-values of the true next obs.
        reward: (B,). terminated: (B,) bool.
    Returns:
        (B,) targets.
    """
    best = jnp.argmax(q_next_online if double_dqn else q_next_target, axis=-1)
    q_next = jnp.take_along_axis(q_next_target, best[:, None], axis=-1)[:, 0]
    return reward + gamma * (1.0 - terminated.astype(reward.dtype)) * q_next


def linear_epsilon(config: Config, env_steps: jax.Array) -> jax.Array:
    """Epsilon after `env_steps` env steps: linear from initial to final over
    `exploration_fraction * total_timesteps`, then constant."""
    frac = env_steps / max(config.exploration_fraction * config.total_timesteps, 1.0)
    eps = config.exploration_initial_eps + frac * (
        config.exploration_final_eps - config.exploration_initial_eps
    )
    return jnp.maximum(eps, config.exploration_final_eps)


class TrainFns(NamedTuple):
    """Pieces of `train`, so a host loop can run jitted chunks of iterations between logs."""

    init: Callable[[jax.Array], RunnerState]
    iteration: Callable[[RunnerState, Any], tuple[RunnerState, dict[str, jax.Array]]]
    num_iterations: int
    network: QNetwork


# The replay's observations (obs and next_obs) must fit comfortably in host memory.
MAX_REPLAY_BYTES = 16 * 2**30


def _check_replay_memory(config: Config, transitions: int, obs_shape, obs_dtype) -> None:
    obs_bytes = int(np.prod(obs_shape)) * jnp.dtype(obs_dtype).itemsize
    need = 2 * transitions * obs_bytes
    if need > MAX_REPLAY_BYTES:
        fits = MAX_REPLAY_BYTES // (2 * obs_bytes)
        raise ValueError(
            f"buffer_size={config.buffer_size}: the replay would hold {need / 2**30:.1f} GiB of "
            f"observations ({obs_bytes} bytes each, obs and next_obs); at most "
            f"{MAX_REPLAY_BYTES // 2**30} GiB, i.e. buffer_size <= {fits}"
        )


def _check(config: Config, transitions_per_step: int) -> None:
    positive = ("num_envs", "total_timesteps", "buffer_size", "batch_size", "num_seeds",
                "target_update_interval", "hidden_sizes")  # fmt: skip
    for name in positive:
        value = getattr(config, name)
        if (len(value) == 0 or min(value) < 1) if isinstance(value, tuple) else value < 1:
            raise ValueError(f"{name}={value!r} must be >= 1")
    if config.gradient_steps < 0:
        raise ValueError(f"gradient_steps={config.gradient_steps} must be >= 0")
    if config.action == "ContinuousAction":
        raise ValueError(
            "action='ContinuousAction': DQN needs a discrete action type "
            "('DiscreteMetaAction' or 'DiscreteAction'); the PPO learners (IPPO, MAPPO, A2C) "
            "take continuous actions"
        )
    if config.num_agents < 1:
        raise ValueError(f"controlled_vehicles={config.num_agents} must be >= 1")
    if not 0.0 < config.tau <= 1.0:
        raise ValueError(f"tau={config.tau} must be in (0, 1]")
    if not 0.0 < config.gamma <= 1.0:
        raise ValueError(f"gamma={config.gamma} must be in (0, 1]")
    if not 0.0 <= config.exploration_fraction <= 1.0:
        raise ValueError(f"exploration_fraction={config.exploration_fraction} not in [0, 1]")
    for name in ("exploration_initial_eps", "exploration_final_eps"):
        if not 0.0 <= getattr(config, name) <= 1.0:
            raise ValueError(f"{name}={getattr(config, name)} must be in [0, 1]")
    if config.total_timesteps < config.num_envs:
        raise ValueError(
            f"total_timesteps={config.total_timesteps} < num_envs={config.num_envs}: "
            "no iteration would run"
        )
    if config.buffer_size < transitions_per_step:
        raise ValueError(
            f"buffer_size={config.buffer_size} < num_envs * controlled_vehicles = "
            f"{transitions_per_step}: one env step would overwrite itself"
        )
    if config.batch_size > config.buffer_size:
        raise ValueError(f"batch_size={config.batch_size} > buffer_size={config.buffer_size}")
    if config.batch_size % config.num_envs:
        raise ValueError(
            f"batch_size={config.batch_size} must be a multiple of num_envs="
            f"{config.num_envs} (each gradient step samples every env's replay equally)"
        )
    if not config.batch_size <= max(config.learning_starts, 1) <= config.buffer_size:
        raise ValueError(
            f"learning_starts={config.learning_starts} must be in "
            f"[batch_size={config.batch_size}, buffer_size={config.buffer_size}]"
        )


def make_train_fns(config: Config, num_devices: int = 1) -> TrainFns:
    """Build `init` and `iteration` (pure, vmappable over seeds). One iteration steps the
    `num_envs` envs once with the epsilon-greedy policy, adds the transitions to the buffer
    and, once the buffer holds `learning_starts` transitions, takes `gradient_steps`
    gradient steps.

    `num_devices`: `init` builds the whole batch; `iteration` steps one device's share of
    the envs (and of the replay) and sums gradients across devices, for
    `algos.parallel.shard` (with 1, it is the whole single-device function).
    """
    env, env_params = make_env(config)
    num_envs, num_agents = config.num_envs, env.num_agents
    _check(config, num_envs * num_agents)
    col = parallel.collectives(num_envs, num_devices)
    num_iterations = config.total_timesteps // num_envs
    network = make_network(config, env.num_actions, len(env.env_config.single_observation_shape))
    obs_shape = env.observation_shape[1:]  # one agent's
    float_dtype = jnp.float32
    # Images (uint8: GrayscaleObservation, OccupancyGrid as_image) stay uint8 in the replay.
    obs_dtype = jnp.dtype(env.env_config.observation_dtype)
    capacity = -(-config.buffer_size // (num_envs * num_agents))  # env steps kept per env
    _check_replay_memory(config, capacity * num_envs * num_agents, obs_shape, obs_dtype)
    min_steps = -(-max(config.learning_starts, config.batch_size) // (num_envs * num_agents))
    per_env = config.batch_size // num_envs

    def init(rng) -> RunnerState:
        rng, key_net, key_env = jax.random.split(rng, 3)
        dummy_obs = jnp.zeros((1, *obs_shape), obs_dtype)
        network_params = network.init(key_net, dummy_obs)
        tx = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(config.lr))
        train_state = DQNTrainState.create(
            apply_fn=network.apply,
            params=network_params,
            target_params=jax.tree.map(jnp.copy, network_params),
            gradient_steps=jnp.zeros((), jnp.int32),
            tx=tx,
        )
        obs, env_state = jax.vmap(env.reset_env, in_axes=(0, None))(
            jax.random.split(key_env, num_envs), env_params
        )
        item = Transition(
            obs=dummy_obs[0],
            action=jnp.zeros((), jnp.int32),
            reward=jnp.zeros((), float_dtype),
            next_obs=dummy_obs[0],
            terminated=jnp.zeros((), bool),
            valid=jnp.zeros((), bool),
        )
        return RunnerState(
            train_state=train_state,
            replay=replay.init(item, num_envs, capacity, num_agents),
            env_state=env_state,
            last_obs=obs.astype(obs_dtype),
            alive=jnp.ones((num_envs, num_agents), bool),
            ep_return=jnp.zeros((num_envs, num_agents), float_dtype),
            ep_crashed=jnp.zeros((num_envs, num_agents), bool),
            ep_length=jnp.zeros((num_envs,), jnp.int32),
            env_steps=jnp.zeros((), jnp.int32),
            rng=rng,
        )

    def _loss(params, target_params, batch: Transition, count):
        """This device's part of the batch loss and mean Q: sums over its samples
        divided by the global count of valid ones."""
        q = network.apply(params, batch.obs)
        q_taken = jnp.take_along_axis(q, batch.action[:, None], axis=-1)[:, 0]
        next_obs = batch.next_obs
        q_next_target = network.apply(target_params, next_obs)
        q_next_online = network.apply(params, next_obs) if config.double_dqn else q_next_target
        y = td_targets(
            q_next_target, q_next_online, batch.reward, batch.terminated,
            config.gamma, config.double_dqn,
        )  # fmt: skip
        y = jax.lax.stop_gradient(y)
        weight = batch.valid.astype(float_dtype)
        loss = jnp.sum(optax.huber_loss(q_taken, y) * weight) / count
        return loss, jnp.sum(q_taken * weight) / count

    def _learn(train_state, storage, steps, key):
        """`gradient_steps` gradient steps on batches of the replay after `steps` adds."""

        def gradient_step(train_state, key):
            return _gradient_step(train_state, storage, steps, key)

        keys = jax.random.split(key, config.gradient_steps)
        train_state, (loss, q_mean) = jax.lax.scan(gradient_step, train_state, keys)
        return train_state, jnp.mean(loss), jnp.mean(q_mean)

    def _gradient_step(train_state, storage, steps, key):
        batch = replay.sample(storage, steps, col.env_keys(key), per_env)
        count = jnp.maximum(col.psum(jnp.sum(batch.valid.astype(float_dtype))), 1.0)
        (loss, q_mean), grads = jax.value_and_grad(_loss, has_aux=True)(
            train_state.params, train_state.target_params, batch, count
        )
        grads, loss, q_mean = col.psum((grads, loss, q_mean))
        train_state = train_state.apply_gradients(grads=grads)
        steps = train_state.gradient_steps + 1
        update_target = steps % config.target_update_interval == 0
        target_params = jax.tree.map(
            lambda t, p: jnp.where(update_target, config.tau * p + (1.0 - config.tau) * t, t),
            train_state.target_params,
            train_state.params,
        )
        train_state = train_state.replace(target_params=target_params, gradient_steps=steps)
        return train_state, (loss, q_mean)

    def _skip(train_state, storage, steps, key):
        nan = jnp.full((), jnp.nan, float_dtype)
        return train_state, nan, nan

    def iteration(rs: RunnerState, unused=None):
        rng, key_eps, key_rand, key_step, key_learn = jax.random.split(rs.rng, 5)

        # EPSILON-GREEDY ACTION (one decision per agent; one key per env)
        epsilon = linear_epsilon(config, rs.env_steps)
        greedy = greedy_action(network, rs.train_state.params, rs.last_obs)
        random = jax.vmap(lambda k: jax.random.randint(k, (num_agents,), 0, env.num_actions))(
            col.env_keys(key_rand)
        )
        explore = jax.vmap(lambda k: jax.random.uniform(k, (num_agents,)))(col.env_keys(key_eps))
        action = jnp.where(explore < epsilon, random.astype(jnp.int32), greedy)

        # STEP ENV
        obs, env_state, reward, terminated, truncated, info = jax.vmap(
            env.step_auto_reset, in_axes=(0, 0, 0, None)
        )(col.env_keys(key_step), rs.env_state, action, env_params)
        done = info["done"]  # (num_envs,) the episode ended; the env was reset
        valid = rs.alive
        transitions = Transition(
            obs=rs.last_obs,
            action=action,
            reward=reward,
            next_obs=info["final_observation"],
            terminated=terminated,
            valid=valid,
        )
        step = rs.env_steps // num_envs  # env steps added before this one
        storage = replay.add(rs.replay, transitions, step)

        # LEARN
        learn = (config.gradient_steps > 0) & (step + 1 >= min_steps)
        train_state, loss, q_mean = jax.lax.cond(
            learn, _learn, _skip, rs.train_state, storage, step + 1, key_learn
        )

        # EPISODE STATISTICS (per agent, over the steps it was alive)
        sums, episodes = track_episodes(rs, reward, info["crashed"], terminated, done,
                                        info["speed"])  # fmt: skip
        stats = {
            "env_steps": rs.env_steps + num_envs,
            **col.psum(sums),
            "loss": loss,
            "q_mean": q_mean,
            "epsilon": epsilon,
        }
        rs = RunnerState(
            train_state=train_state,
            replay=storage,
            env_state=env_state,
            last_obs=obs.astype(obs_dtype),
            **episodes,
            env_steps=rs.env_steps + num_envs,
            rng=rng,
        )
        return rs, stats

    return TrainFns(init, iteration, num_iterations, network)


def summarize(stats: dict[str, Any], num_agents: int) -> dict[str, float]:
    """Means over a run of iterations of `iteration`'s stats (NumPy, any leading axes):
    per-agent episode return and crash rate of the episodes that finished, episode length,
    speed over valid agent steps, mean loss / Q over the iterations that learned."""
    s = {k: np.asarray(v) for k, v in stats.items()}
    episodes = max(float(s["episodes"].sum()), 1.0)
    learned = ~np.isnan(s["loss"])
    mean_learned = lambda x: float(x[learned].mean()) if learned.any() else float("nan")  # noqa: E731
    return {
        "env_steps": int(s["env_steps"].max()),
        "episodes": int(s["episodes"].sum()),
        "episode_return": float(s["return_sum"].sum()) / (episodes * num_agents),
        "crash_rate": float(s["crash_sum"].sum()) / (episodes * num_agents),
        "episode_length": float(s["length_sum"].sum()) / episodes,
        "speed": float(s["speed_sum"].sum()) / max(float(s["valid_sum"].sum()), 1.0),
        "loss": mean_learned(s["loss"]),
        "q_mean": mean_learned(s["q_mean"]),
        "epsilon": float(s["epsilon"].reshape(-1)[-1]),
    }


def make_train(config: Config) -> Callable[[jax.Array], dict]:
    """`train(rng) -> {"runner_state", "metrics"}`; metrics are (num_iterations,) per-iteration
    stats (sums over envs; see `summarize`).

    Example:
        >>> keys = jax.random.split(jax.random.key(config.seed), config.num_seeds)
        >>> out = jax.jit(jax.vmap(make_train(config)))(keys)
    """
    fns = make_train_fns(config)

    def train(rng):
        runner_state = fns.init(rng)
        runner_state, metrics = jax.lax.scan(fns.iteration, runner_state, None, fns.num_iterations)
        return {"runner_state": runner_state, "metrics": metrics}

    return train


def main():
    config = tyro.cli(Config)
    keys = jax.random.split(jax.random.key(config.seed), config.num_seeds)
    train = jax.jit(jax.vmap(make_train(config)), compiler_options=jaxhighway.compiler_options())
    out = jax.block_until_ready(train(keys))
    last = jax.tree.map(lambda x: np.asarray(x)[:, -1000:], out["metrics"])
    for name, value in summarize(last, config.num_agents).items():
        print(f"{name:>16}: {value:.4g}")


if __name__ == "__main__":
    main()
