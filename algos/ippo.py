"""Independent PPO (IPPO) with one shared actor-critic, for multi-agent jaxhighway.

Origin: PureJaxRL `purejaxrl/ppo.py` (Lu et al. 2022, "Discovered Policy Optimisation") and
JaxMARL `baselines/IPPO/ippo_ff_mpe.py` (Rutherford et al. 2023); IPPO after de Witt et al.
2020, "Is Independent Learning All You Need in the StarCraft Multi-Agent Challenge?".

Differences from PureJaxRL / JaxMARL:
- A typed, frozen `Config` (CleanRL/tyro style) instead of a mutable dict; derived sizes are
  computed once in `make_train_fns`.
- The flat actor batch is `num_envs * num_agents` via `jnp.reshape` (no per-agent dicts).
- `terminated` and `truncated` are kept apart. Every transition bootstraps from the value of
  its *true* next observation, `info["final_observation"]` (the pre-auto-reset observation),
  times `1 - terminated`; the GAE recursion is cut at every episode end. So truncation (time
  limit, or the episode ending because agent 0 crashed) bootstraps, termination does not.
- An agent that crashed while the episode goes on keeps `terminated=True`; its later
  transitions are masked out of every loss term and statistic (`Transition.valid`).
- Metrics are reduced to scalars inside the scan. Progress logging is done on the host
  between jitted chunks of updates (`TrainFns.update_step` scanned by the caller), not with
  `jax.debug.callback`; the scanned `metrics` history is the record of truth.
- Evaluation (greedy/random/idle on shared episodes) and checkpoints live in
  `algos/evaluation.py`.
- Data-parallel over devices (`algos.parallel`), with the same updates on any device
  count: actions are sampled with one key per env, minibatches are stratified per env
  (each minibatch takes `num_steps * num_agents / num_minibatches` of every env's samples,
  in a per-env random order), and the losses, advantage normalisation and statistics are
  global sums over global counts.
"""

import dataclasses
import sys
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import optax
import tyro
from flax.training.train_state import TrainState

import jaxhighway
from algos import parallel
from algos.common import (  # noqa: F401
    EnvId,
    RunConfig,
    env_config,
    make_env,
    network_for,
    track_episodes,
)
from algos.networks import MLP, ActorCritic  # noqa: F401  (the algorithm API)

NAME = "ippo"


@dataclasses.dataclass(frozen=True)
class Config(RunConfig):
    """IPPO on multi-agent highway: K controlled vehicles share one policy."""

    env_id: EnvId = "highway-v0"
    """jaxhighway env id (mirrors highway-env)."""
    controlled_vehicles: int = 3
    """Number of controlled vehicles (agents), all driven by the shared policy."""
    vehicles_count: int | None = None
    """Number of uncontrolled IDM/MOBIL traffic vehicles (None: 10 on the highway; merge
    has its fixed traffic)."""

    # PPO
    num_envs: int = 1024
    """Parallel environments (each holds `controlled_vehicles` actors)."""
    num_steps: int = 16
    """Rollout length per env per update."""
    total_timesteps: int = 1_769_472
    """Total env steps (summed over envs; agent transitions are this times num_agents)."""
    update_epochs: int = 4
    """PPO epochs over each rollout."""
    num_minibatches: int = 4
    """Minibatches per epoch (the actor batch num_steps*num_envs*num_agents is split)."""
    lr: float = 1e-3
    """Adam learning rate."""
    anneal_lr: bool = True
    """Linearly anneal the learning rate to 0 over training."""
    gamma: float = 0.93
    """Discount factor; sets the speed/safety trade-off (a crash forfeits ~r/(1-gamma)):
    0.99 crawls at 20 m/s, 0.9 drives at 25 m/s with more crashes."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_eps: float = 0.2
    """PPO ratio clip (also used for value clipping)."""
    ent_coef: float = 0.01
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    hidden_sizes: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the actor and of the critic MLPs."""
    activation: Literal["tanh", "relu"] = "tanh"
    """Hidden activation."""
    optimizer: Literal["adam", "rmsprop"] = "adam"
    """Adam (eps 1e-5), or RMSprop (decay 0.99, eps 1e-5 outside the square root: SB3's
    A2C, PyTorch's RMSprop)."""
    normalize_advantages: bool = True
    """Normalise the advantages of each minibatch to mean 0, std 1 (PPO; SB3's A2C does
    not)."""
    log_std_init: float = 0.0
    """ContinuousAction only: initial log standard deviation of the Gaussian policy."""

    @property
    def resolved_env_id(self) -> str:
        return self.env_id

    @property
    def num_agents(self) -> int:
        return self.controlled_vehicles

    @property
    def num_vehicles(self) -> int:
        return self.vehicles_count


def make_network(
    config: Config, num_actions: int, obs_ndim: int = 2, continuous: bool = False
) -> ActorCritic:
    """`num_actions`: discrete actions, or ContinuousAction's vector length (`continuous`)."""
    return ActorCritic(num_actions, tuple(config.hidden_sizes), config.activation, obs_ndim,
                       continuous=continuous, log_std_init=config.log_std_init)  # fmt: skip


# The critic's input from the agents' observations (num_envs, num_agents, ...), or None:
# IPPO's critic reads each actor's own observation (`algos.mappo` gives a global state).
critic_input = None


def init_inputs(env) -> tuple[jax.Array, ...]:
    """Example inputs of `network.init` for one actor (observation; critic input)."""
    return (jnp.zeros((1, *env.observation_shape[1:])),)


def greedy_action(network: ActorCritic, params: Any, obs: jax.Array) -> jax.Array:
    """Most likely action of the actor: (..., *observation shape) -> (...) int32, or the
    Gaussian's mean (..., action_dim) for ContinuousAction."""
    pi = network.apply(params, obs, method=ActorCritic.policy)
    if network.continuous:
        return pi.mean()
    return jnp.argmax(pi.logits, axis=-1).astype(jnp.int32)


def sample_actions(pi, keys: jax.Array, num_agents: int) -> jax.Array:
    """One draw of `pi` per env key, so that the draws do not depend on how the envs are
    split over devices.

    Args:
        pi: Categorical over (num_envs * num_agents,) actions, or a diagonal Gaussian
            over (num_envs * num_agents, action_dim).
        keys: (num_envs,) PRNG keys.

    Returns:
        (num_envs * num_agents,) int32 actions, or (num_envs * num_agents, action_dim).
    """
    num_envs = keys.shape[0]
    if isinstance(pi, distrax.Categorical):
        logits = pi.logits.reshape((num_envs, num_agents, -1))
        return jax.vmap(jax.random.categorical)(keys, logits).reshape(-1)
    loc, scale = pi.loc, pi.scale_diag
    noise = jax.vmap(lambda k: jax.random.normal(k, (num_agents, loc.shape[-1]), loc.dtype))(keys)
    return loc + scale * noise.reshape(loc.shape)


def optimizer(config: Config, learning_rate) -> optax.GradientTransformation:
    """Gradient-norm clipping, then Adam or RMSprop (`config.optimizer`)."""
    if config.optimizer == "rmsprop":
        opt = optax.rmsprop(learning_rate, decay=0.99, eps=1e-5, eps_in_sqrt=False)
    else:
        opt = optax.adam(learning_rate, eps=1e-5)
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), opt)


class Transition(NamedTuple):
    obs: jax.Array  # (num_actors, obs_vehicles, num_features)
    critic_obs: jax.Array | None  # (num_actors, ...) the critic's input; None: obs
    action: jax.Array  # (num_actors,) int32, or (num_actors, action_dim) ContinuousAction
    log_prob: jax.Array  # (num_actors,)
    value: jax.Array  # (num_actors,) V(obs)
    next_value: jax.Array  # (num_actors,) V(final_observation), the true next obs
    reward: jax.Array  # (num_actors,)
    terminated: jax.Array  # (num_actors,) no bootstrap
    cut: jax.Array  # (num_actors,) the episode (or this agent's part of it) ended here
    valid: jax.Array  # (num_actors,) the agent had not terminated before this step


class RunnerState(NamedTuple):
    # The fields with an env axis, split over devices (`algos.parallel.specs`).
    ENV_FIELDS = ("env_state", "last_obs", "alive", "ep_return", "ep_crashed", "ep_length")

    train_state: TrainState
    env_state: Any  # jaxhighway.EnvState, batched over num_envs
    last_obs: jax.Array  # (num_envs, num_agents, obs_vehicles, num_features)
    alive: jax.Array  # (num_envs, num_agents) not yet terminated in this episode
    ep_return: jax.Array  # (num_envs, num_agents) running per-agent return
    ep_crashed: jax.Array  # (num_envs, num_agents)
    ep_length: jax.Array  # (num_envs,)
    env_steps: jax.Array  # () int32, env steps done so far
    rng: jax.Array
    env_params: Any  # jaxhighway.EnvParams the envs run with (vmappable: e.g. traffic)


def compute_gae(
    value: jax.Array,
    next_value: jax.Array,
    reward: jax.Array,
    terminated: jax.Array,
    cut: jax.Array,
    gamma: float,
    gae_lambda: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation over a rollout, time axis first.

    delta_t = r_t + gamma * (1 - terminated_t) * next_value_t - value_t
    A_t = delta_t + gamma * lambda * (1 - cut_t) * A_{t+1},   A_T = 0

    `next_value_t` is the value of the true next observation (pre-reset), so truncated
    transitions bootstrap and the rollout end needs no separate last value.

    Args:
        value, next_value, reward: (num_steps, ...) float.
        terminated, cut: (num_steps, ...) bool.

    Returns:
        (advantages, value targets), both (num_steps, ...).
    """
    not_term = 1.0 - terminated.astype(value.dtype)
    not_cut = 1.0 - cut.astype(value.dtype)

    def _step(gae, x):
        v, nv, r, nt, nc = x
        delta = r + gamma * nv * nt - v
        gae = delta + gamma * gae_lambda * nc * gae
        return gae, gae

    _, advantages = jax.lax.scan(
        _step,
        jnp.zeros_like(value[0]),
        (value, next_value, reward, not_term, not_cut),
        reverse=True,
        unroll=16,
    )
    return advantages, advantages + value


class TrainFns(NamedTuple):
    """Pieces of `train`, so a host loop can run jitted chunks of updates between logs."""

    init: Callable[[jax.Array], RunnerState]
    update_step: Callable[[RunnerState], tuple[RunnerState, dict[str, jax.Array]]]
    rollout: Callable[[RunnerState], tuple[RunnerState, Transition]]
    num_updates: int
    network: ActorCritic


def make_train_fns(config: Config, algo=None, num_devices: int = 1) -> TrainFns:
    """Build `init`, `rollout` and `update_step` (all pure, vmappable over seeds).

    `algo`: the module whose `make_network`, `critic_input` and `init_inputs` to use
    (default this one, IPPO; `algos.mappo` passes itself for a centralised critic).
    `num_devices`: `init` builds the whole batch of `num_envs` envs; `rollout` and
    `update_step` step one device's share of it and reduce across devices, for
    `algos.parallel.shard` (with 1, they are the whole single-device functions).
    """
    algo = sys.modules[__name__] if algo is None else algo
    env, env_params = make_env(config)
    num_envs, num_steps, num_agents = config.num_envs, config.num_steps, env.num_agents
    num_updates = config.total_timesteps // (num_steps * num_envs)
    env_samples = num_steps * num_agents  # one env's samples in a rollout
    if num_updates < 1:
        raise ValueError(
            f"total_timesteps={config.total_timesteps} < num_steps*num_envs="
            f"{num_steps * num_envs}: no update would run"
        )
    if env_samples % config.num_minibatches:
        raise ValueError(
            f"num_minibatches={config.num_minibatches} must divide num_steps * "
            f"controlled_vehicles = {env_samples} (every minibatch takes an equal share "
            "of each env's samples)"
        )
    col = parallel.collectives(num_envs, num_devices)
    local_envs = col.local_envs
    num_actors = local_envs * num_agents  # on this device
    network = network_for(algo, config, env)
    obs_shape = env.observation_shape[1:]  # one agent's
    example_inputs = algo.init_inputs(env)
    critic_shape = example_inputs[-1].shape[1:]  # one actor's critic input

    def critic_batch(obs):
        """(num_envs, num_agents, *obs_shape) -> (num_actors, *critic_shape), or None
        where the critic reads the observation (IPPO: no second copy in the rollout)."""
        if algo.critic_input is None:
            return None
        return algo.critic_input(obs).reshape((num_actors, *critic_shape))

    def linear_schedule(count):
        frac = 1.0 - (count // (config.num_minibatches * config.update_epochs)) / num_updates
        return config.lr * frac

    def init(rng, params=None) -> RunnerState:
        """The first runner state; `params`: env params to train with instead of the
        config's (same config, e.g. another traffic mixture; vmap over them freely)."""
        params = env_params if params is None else params
        # INIT NETWORK
        rng, _rng = jax.random.split(rng)
        network_params = network.init(_rng, *example_inputs)
        tx = optimizer(config, linear_schedule if config.anneal_lr else config.lr)
        train_state = TrainState.create(apply_fn=network.apply, params=network_params, tx=tx)

        # INIT ENV
        rng, _rng = jax.random.split(rng)
        reset_rng = jax.random.split(_rng, num_envs)
        obsv, env_state = jax.vmap(env.reset_env, in_axes=(0, None))(reset_rng, params)
        return RunnerState(
            train_state=train_state,
            env_state=env_state,
            last_obs=obsv,
            alive=jnp.ones((num_envs, num_agents), bool),
            ep_return=jnp.zeros((num_envs, num_agents), jnp.float32),
            ep_crashed=jnp.zeros((num_envs, num_agents), bool),
            ep_length=jnp.zeros((num_envs,), jnp.int32),
            env_steps=jnp.zeros((), jnp.int32),
            rng=rng,
            env_params=params,
        )

    # COLLECT TRAJECTORIES
    def _env_step(runner_state: RunnerState, unused):
        rs = runner_state
        params = rs.train_state.params

        # SELECT ACTION (one key per env: the same draws on any device count)
        rng, _rng = jax.random.split(rs.rng)
        obs_batch = rs.last_obs.reshape((num_actors, *obs_shape))
        critic_obs = critic_batch(rs.last_obs)
        pi, value = network.apply(params, obs_batch, critic_obs)
        action = sample_actions(pi, col.env_keys(_rng), num_agents)
        log_prob = pi.log_prob(action)

        # STEP ENV
        rng, _rng = jax.random.split(rng)
        obsv, env_state, reward, terminated, truncated, info = jax.vmap(
            env.step_auto_reset, in_axes=(0, 0, 0, None)
        )(col.env_keys(_rng), rs.env_state,
          action.reshape((local_envs, num_agents, *action.shape[1:])), rs.env_params)  # fmt: skip
        done = info["done"]  # (num_envs,) episode over, env auto-reset
        final_obs = info["final_observation"]
        final_critic = critic_batch(final_obs)
        if final_critic is None:
            final_critic = final_obs.reshape((num_actors, *obs_shape))
        next_value = network.apply(params, final_critic, method=ActorCritic.value)
        valid = rs.alive
        cut = terminated | truncated | done[:, None]
        transition = Transition(
            obs=obs_batch,
            critic_obs=critic_obs,
            action=action,
            log_prob=log_prob,
            value=value,
            next_value=next_value,
            reward=reward.reshape(num_actors).astype(jnp.float32),
            terminated=terminated.reshape(num_actors),
            cut=cut.reshape(num_actors),
            valid=valid.reshape(num_actors),
        )

        # EPISODE STATISTICS (per agent, over the steps it was alive)
        stats, episodes = track_episodes(rs, reward, info["crashed"], terminated, done,
                                         info["speed"])  # fmt: skip
        runner_state = RunnerState(
            train_state=rs.train_state,
            env_state=env_state,
            last_obs=obsv,
            **episodes,
            env_steps=rs.env_steps + num_envs,
            rng=rng,
            env_params=rs.env_params,
        )
        return runner_state, (transition, stats)

    def rollout(runner_state: RunnerState):
        runner_state, (traj_batch, _) = jax.lax.scan(_env_step, runner_state, None, num_steps)
        return runner_state, traj_batch

    # TRAIN LOOP
    def _update_step(runner_state: RunnerState, unused=None):
        runner_state, (traj_batch, stats) = jax.lax.scan(_env_step, runner_state, None, num_steps)

        # CALCULATE ADVANTAGE
        def _calculate_gae(traj_batch: Transition):
            return compute_gae(
                traj_batch.value,
                traj_batch.next_value,
                traj_batch.reward,
                traj_batch.terminated,
                traj_batch.cut,
                config.gamma,
                config.gae_lambda,
            )

        advantages, targets = _calculate_gae(traj_batch)

        # UPDATE NETWORK
        def _loss_fn(params, traj, gae, targets, count):
            """This device's part of the minibatch loss: sums over its samples divided
            by the global sample count (the device parts sum to the global mean)."""
            pi, value = network.apply(params, traj.obs, traj.critic_obs)
            log_prob = pi.log_prob(traj.action)
            mask = traj.valid.astype(value.dtype)

            def mean(x):
                return jnp.sum(x * mask) / count

            # CALCULATE VALUE LOSS
            value_pred_clipped = traj.value + (value - traj.value).clip(
                -config.clip_eps, config.clip_eps
            )
            value_losses = jnp.square(value - targets)
            value_losses_clipped = jnp.square(value_pred_clipped - targets)
            value_loss = 0.5 * mean(jnp.maximum(value_losses, value_losses_clipped))

            # CALCULATE ACTOR LOSS
            log_ratio = log_prob - traj.log_prob
            ratio = jnp.exp(log_ratio)
            loss_actor1 = ratio * gae
            loss_actor2 = jnp.clip(ratio, 1.0 - config.clip_eps, 1.0 + config.clip_eps) * gae
            loss_actor = -mean(jnp.minimum(loss_actor1, loss_actor2))
            entropy = mean(pi.entropy())

            total_loss = loss_actor + config.vf_coef * value_loss - config.ent_coef * entropy
            approx_kl = mean((ratio - 1.0) - log_ratio)
            clip_frac = mean(jnp.abs(ratio - 1.0) > config.clip_eps)
            return total_loss, (value_loss, loss_actor, entropy, approx_kl, clip_frac)

        def _update_minbatch(train_state, batch_info):
            traj, gae, targets = batch_info
            # Global count and advantage normalisation (they do not depend on params).
            mask = traj.valid.astype(gae.dtype)
            count, gae_sum = col.psum((jnp.sum(mask), jnp.sum(gae * mask)))
            count = jnp.maximum(count, 1.0)
            if config.normalize_advantages:
                gae_mean = gae_sum / count
                gae_std = jnp.sqrt(col.psum(jnp.sum(jnp.square(gae - gae_mean) * mask)) / count)
                gae = (gae - gae_mean) / (gae_std + 1e-8)
            grad_fn = jax.value_and_grad(_loss_fn, has_aux=True)
            losses, grads = grad_fn(train_state.params, traj, gae, targets, count)
            grads, (total_loss, aux) = col.psum((grads, losses))
            train_state = train_state.apply_gradients(grads=grads)
            return train_state, (total_loss, *aux)

        def _minibatches(x, order):
            """(num_steps, num_actors, ...) -> (num_minibatches, local_envs * share, ...):
            minibatch m holds the m-th `share` of every env's samples in `order`."""
            share = env_samples // config.num_minibatches
            x = x.reshape((num_steps, local_envs, num_agents, *x.shape[2:]))
            x = jnp.moveaxis(x, 0, 1).reshape((local_envs, env_samples, *x.shape[3:]))
            x = jax.vmap(lambda samples, o: samples[o])(x, order)
            x = x.reshape((local_envs, config.num_minibatches, share, *x.shape[2:]))
            return jnp.moveaxis(x, 1, 0).reshape((config.num_minibatches, -1, *x.shape[3:]))

        def _update_epoch(update_state, unused):
            train_state, traj_batch, advantages, targets, rng = update_state
            rng, _rng = jax.random.split(rng)
            order = jax.vmap(jax.random.permutation, in_axes=(0, None))(
                col.env_keys(_rng), env_samples
            )
            batch = (traj_batch, advantages, targets)
            minibatches = jax.tree.map(lambda x: _minibatches(x, order), batch)
            train_state, losses = jax.lax.scan(_update_minbatch, train_state, minibatches)
            return (train_state, traj_batch, advantages, targets, rng), losses

        rng, _rng = jax.random.split(runner_state.rng)
        update_state = (runner_state.train_state, traj_batch, advantages, targets, _rng)
        update_state, losses = jax.lax.scan(_update_epoch, update_state, None, config.update_epochs)
        runner_state = runner_state._replace(train_state=update_state[0], rng=rng)

        # METRICS (scalars)
        stats = col.psum(jax.tree.map(jnp.sum, stats))
        finished = jnp.maximum(stats["episodes"], 1)
        loss_names = ("total_loss", "value_loss", "actor_loss", "entropy", "approx_kl", "clip_frac")
        metrics = {
            "env_steps": runner_state.env_steps,
            "episodes": stats["episodes"],
            "episode_return": stats["return_sum"] / (finished * num_agents),
            "crash_rate": stats["crash_sum"] / (finished * num_agents),
            "episode_length": stats["length_sum"] / finished,
            "speed": stats["speed_sum"] / jnp.maximum(stats["valid_sum"], 1),
            **{name: jnp.mean(x) for name, x in zip(loss_names, losses, strict=True)},
        }
        return runner_state, metrics

    return TrainFns(init, _update_step, rollout, num_updates, network)


def setting_functions(module_name: str) -> tuple[Callable, Callable]:
    """`make_train_fns(config, num_devices=1)` and `make_train(config)` for a PPO setting's
    module (`algos.mappo`, `algos.a2c`): IPPO's, with that module's `make_network`,
    `critic_input` and `init_inputs`."""

    def setting_train_fns(config: Config, num_devices: int = 1) -> TrainFns:
        return make_train_fns(config, sys.modules[module_name], num_devices)

    def setting_train(config: Config) -> Callable[[jax.Array], dict]:
        return make_train(config, sys.modules[module_name])

    return setting_train_fns, setting_train


def make_train(config: Config, algo=None) -> Callable[[jax.Array], dict]:
    """`train(rng) -> {"runner_state", "metrics"}`; metrics are (num_updates,) scalars
    (`algo`: see `make_train_fns`).

    Example:
        >>> keys = jax.random.split(jax.random.key(config.seed), config.num_seeds)
        >>> out = jax.jit(jax.vmap(make_train(config)))(keys)
    """
    fns = make_train_fns(config, algo)

    def train(rng):
        runner_state = fns.init(rng)
        runner_state, metrics = jax.lax.scan(fns.update_step, runner_state, None, fns.num_updates)
        return {"runner_state": runner_state, "metrics": metrics}

    return train


def main(algo=None):
    """Train from the command line and print the last update's metrics (`algo`: see
    `make_train_fns`; its `Config` is parsed)."""
    config = tyro.cli(Config if algo is None else algo.Config)
    keys = jax.random.split(jax.random.key(config.seed), config.num_seeds)
    train = make_train(config, algo)
    train = jax.jit(jax.vmap(train), compiler_options=jaxhighway.compiler_options())
    out = jax.block_until_ready(train(keys))
    metrics = jax.tree.map(lambda x: np.asarray(x)[:, -1], out["metrics"])
    for name, value in metrics.items():
        print(f"{name:>16}: {np.array2string(value, precision=4)}")


if __name__ == "__main__":
    main()
