"""Lock-step runs: highway-env and jaxhighway stepped with the same actions, compared at every
env step (and optionally every frame)."""

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from parity.compare import compare_vehicles
from parity.mixed_traffic import mix_traffic
from parity.state_translate import from_highway_env, state_from_highway_env

Policy = Callable[[int, np.random.Generator], Any]


def make_policy(
    name: str, num_agents: int, multi_agent: bool, num_actions: int = 5, action_size: int = 0
) -> Policy:
    """Action sequence generator. Discrete actions (`num_actions` ids): "random", "idle"
    (DiscreteMetaAction's IDLE, id 1) or "lanes" (scripted DiscreteMetaAction lane
    changes). ContinuousAction (`action_size` > 0): "random" (uniform on [-1, 1] per
    axis), "idle" (zeros), "gentle" (uniform acceleration, steering actions within
    +-0.05: the vehicle stays on the road for a while) or "lanes" (a scripted weave:
    steering pulses of +-0.1 and speed changes)."""
    weave = ((0.0, 0.1), (0.0, -0.1), (0.5, 0.0), (0.0, 0.0), (0.0, -0.1), (0.0, 0.1),
             (-0.5, 0.0), (0.0, 0.0))  # fmt: skip
    script = (0, 1, 1, 3, 2, 2, 1, 4, 0, 1)

    def discrete(t: int, rng: np.random.Generator) -> np.ndarray:
        if name == "random":
            return rng.integers(num_actions, size=num_agents)
        if name == "idle":
            return np.ones(num_agents, np.int64)
        if name == "lanes":
            return np.array([script[(t + k) % len(script)] for k in range(num_agents)])
        raise ValueError(f"unknown policy {name!r}; allowed: 'random', 'idle', 'lanes'")

    def continuous(t: int, rng: np.random.Generator) -> np.ndarray:
        shape = (num_agents, action_size)
        if name == "random":
            return rng.uniform(-1, 1, shape)
        if name == "idle":
            return np.zeros(shape)
        if name == "gentle":
            a = rng.uniform(-1, 1, shape)
            a[:, -1] *= 0.05 if action_size == 2 else 1.0
            return a
        if name == "lanes":
            rows = [weave[(t + k) % len(weave)] for k in range(num_agents)]
            return np.array(rows)[:, 2 - action_size :]
        raise ValueError(f"unknown policy {name!r}; allowed: 'random', 'idle', 'gentle', 'lanes'")

    def policy(t, rng):
        if action_size:
            a = continuous(t, rng)
            return tuple(a) if multi_agent else a[0]
        a = discrete(t, rng)
        return tuple(int(x) for x in a) if multi_agent else int(a[0])

    return policy


@dataclasses.dataclass
class EpisodeResult:
    """Outcome of one lock-step episode.

    Attributes:
        seed: highway-env reset seed.
        steps: env steps run.
        max_errors: max error per field over the episode (position [m], heading, speed,
            obs, reward).
        first_divergence: first step with a discrete mismatch (lane, target lane, crashed,
            terminated/truncated) or an obs/reward error above tolerance, or None.
        mismatches: messages of the first diverging step.
        first_over_tolerance: first step with a position/heading/speed error above
            tolerance but no discrete mismatch (the run goes on), or None.
        terminated_step, truncated_step: step at which highway-env ended the episode.
    """

    seed: int
    steps: int
    max_errors: dict[str, float]
    first_divergence: int | None
    mismatches: list[str]
    first_over_tolerance: int | None
    terminated_step: int | None
    truncated_step: int | None


@functools.cache
def _jitted_step(env):
    return jax.jit(env.step_env)


def run_episode(
    env_id: str,
    config: dict | None,
    seed: int,
    policy: str = "random",
    atol_position: float = 1e-6,
    atol_obs: float = 1e-6,
    atol_reward: float = 1e-9,
    until_truncated: bool = False,
    obs_reward_stop: bool = True,
    bit_exact: bool = False,
    max_steps: int | None = None,
) -> EpisodeResult:
    """Reset highway-env with `seed`, mirror it in jaxhighway, and step both to the end.

    Each step compares every vehicle's position, heading, speed, lane, target lane and
    crashed flag, the observation, agent 0's reward against highway-env's scalar reward,
    and terminated/truncated. A position/heading/speed error above tolerance is recorded
    and the run goes on; it stops at the first discrete divergence, or at the end of
    highway-env's episode (with `until_truncated`, it keeps stepping after a crash until
    the time limit, as highway-env allows). With `obs_reward_stop=False` (float32 runs),
    observation and reward errors above tolerance count as drift, like positions, and
    only discrete events stop the run. `bit_exact` builds the jaxhighway env with
    `jaxhighway.make(..., bit_exact=True)` (the process needs its XLA flag). With
    jaxhighway's `other_vehicles_mixture` in `config`, highway-env's traffic is remixed
    after its reset (`parity.mixed_traffic`). `max_steps` stops an episode that has not
    ended after that many steps (merge-v0 has no time limit, and a kinematic ego may
    never reach its end).
    """
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the envs)

    hw = gym.make(env_id, config=config or {})
    hw.reset(seed=seed)
    if (config or {}).get("other_vehicles_mixture"):
        mix_traffic(hw, config["other_vehicles_mixture"], seed)
    env, params, state = from_highway_env(hw, bit_exact=bit_exact)
    step_fn = _jitted_step(env)
    c = env.env_config
    continuous = c.action_type == "ContinuousAction"
    num_actions, action_size = (0, c.action_size) if continuous else (c.num_actions, 0)
    act = make_policy(policy, env.num_agents, c.multi_agent_action, num_actions, action_size)
    rng = np.random.default_rng(seed)
    key = jax.random.key(0)
    max_errors = {f: 0.0 for f in ("position", "heading", "speed", "obs", "reward")}
    result = EpisodeResult(seed, 0, max_errors, None, [], None, None, None)
    t = 0
    while True:
        action = act(t, rng)
        obs_h, reward_h, terminated_h, truncated_h, _ = hw.step(action)
        obs, state, reward, terminated, truncated, _ = step_fn(
            key, state, np.asarray(action), params
        )
        errors, over, mismatches = compare_vehicles(
            t, state.vehicles, state_from_highway_env(hw).vehicles, atol_position
        )
        # In float64: uint8 observations (OccupancyGrid as_image) would wrap around.
        obs_err = float(np.max(np.abs(np.asarray(obs, np.float64) - np.asarray(obs_h, np.float64))))
        reward0 = float(np.asarray(reward).reshape(-1)[0])
        terminated0 = bool(np.asarray(terminated).reshape(-1)[0])
        truncated0 = bool(np.asarray(truncated).reshape(-1)[0])
        errors.update(obs=obs_err, reward=abs(reward0 - float(reward_h)))
        drift = mismatches if obs_reward_stop else over
        if obs_err > atol_obs:
            drift.append(f"step {t}, obs: max error {obs_err:.3g}")
        if errors["reward"] > atol_reward:
            drift.append(f"step {t}, reward: {reward0} vs {float(reward_h)}")
        if terminated0 != terminated_h or truncated0 != truncated_h:
            mismatches.append(
                f"step {t}, terminated/truncated: {terminated0}/{truncated0} vs "
                f"{terminated_h}/{truncated_h}"
            )
        for f, e in errors.items():
            max_errors[f] = max(max_errors[f], e)
        result.steps = t + 1
        if over and result.first_over_tolerance is None:
            result.first_over_tolerance = t
            result.mismatches = over
        if mismatches:
            result.first_divergence, result.mismatches = t, mismatches
            break
        if terminated_h and result.terminated_step is None:
            result.terminated_step = t
        if truncated_h:
            result.truncated_step = t
        if truncated_h or (terminated_h and not until_truncated):
            break
        if max_steps is not None and t + 1 >= max_steps:
            break
        t += 1
    hw.close()
    return result
