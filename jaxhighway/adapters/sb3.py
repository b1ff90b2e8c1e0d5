"""Stable-Baselines3 `VecEnv` over `JaxHighwayVectorEnv`: SB3 algorithms train on a batch
of jaxhighway envs stepped by one jitted call. Needs stable-baselines3.

    from stable_baselines3 import DQN
    from stable_baselines3.common.vec_env import VecMonitor
    env = VecMonitor(JaxHighwayVecEnv("highway-fast-v0", num_envs=8))
    DQN("MlpPolicy", env).learn(10_000)

SB3's conventions: `step_wait` returns `(obs, rewards, dones, infos)` with
`dones = terminated | truncated`, the finished episode's last observation in
`infos[i]["terminal_observation"]` (the returned obs is already the next episode's first)
and `infos[i]["TimeLimit.truncated"]` for time-limit ends. `seed(s)` seeds env `i` with
`s + i` at the next `reset()`.

On CPU, call `torch.set_num_threads(1)`: torch's intra-op threads and XLA's compete for
the cores, and SB3 then trains ~15x slower (measured on 2 cores).
"""

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from jaxhighway.adapters.gymnasium_env import JaxHighwayVectorEnv


class JaxHighwayVecEnv(VecEnv):
    """SB3 VecEnv of `num_envs` single-agent jaxhighway envs (see `JaxHighwayVectorEnv`)."""

    def __init__(self, env_id: str = "highway-v0", num_envs: int = 8, config: dict | None = None):
        self.venv = JaxHighwayVectorEnv(num_envs, env_id, config)
        self.render_mode = None
        self.config = self.venv.config
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = self._seeds
        if all(s is None for s in seeds):
            obs, _ = self.venv.reset()
        else:
            rng = np.random.default_rng()
            seeds = [int(rng.integers(2**31 - 1)) if s is None else int(s) for s in seeds]
            obs, _ = self.venv.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        time_limit = truncated & ~terminated
        out: list[dict[str, Any]] = [
            {"TimeLimit.truncated": bool(time_limit[i])} for i in range(self.num_envs)
        ]
        for i in np.flatnonzero(dones):
            out[i]["terminal_observation"] = infos["final_obs"][i]
        return obs, reward.astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        target = self if attr_name in ("render_mode", "config") else self.venv
        value = getattr(target, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise NotImplementedError("set_attr: the batched envs share one configuration")

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        raise NotImplementedError(f"env_method({method_name!r}): the envs are batched on device")

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
