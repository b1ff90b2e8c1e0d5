"""Adapters from jaxhighway's functional API to other ecosystems.

- `JaxHighwayEnv`, `JaxHighwayVectorEnv` (gymnasium_env): Gymnasium single and batched
  vector env, registered as "jaxhighway/highway-v0" and "jaxhighway/highway-fast-v0".
- `JaxHighwayVecEnv` (sb3): a Stable-Baselines3 `VecEnv` (needs stable-baselines3).
- `JaxHighwayParallelEnv` (pettingzoo_env): a PettingZoo `ParallelEnv` (needs pettingzoo).
- `JaxMARLHighway` (jaxmarl): a JaxMARL `MultiAgentEnv` (a subclass of jaxmarl's when it
  is installed), flat per-agent observations, for JaxMARL's baselines and wrappers.
- `GymnaxHighway`, `GymnaxLegacyHighway` (gymnax): gymnax `Environment`s (subclasses of
  gymnax's when it is installed), `step` returning gymnax 1.x's 6-tuple or 0.x's 5-tuple
  (`done`), for gymnax clients such as rejax.

Importing this package only imports gymnasium (and registers the ids); each adapter's
module, and its optional dependency, is imported on first use.
"""

import importlib

import gymnasium

GYMNASIUM_IDS = {
    "jaxhighway/highway-v0": "highway-v0",
    "jaxhighway/highway-fast-v0": "highway-fast-v0",
    "jaxhighway/merge-v0": "merge-v0",
    "jaxhighway/merge-v1": "merge-v1",
    "jaxhighway/merge-generic-v0": "merge-generic-v0",
    "jaxhighway/merge-generic-v1": "merge-generic-v1",
    "jaxhighway/roundabout-v0": "roundabout-v0",
    "jaxhighway/roundabout-v1": "roundabout-v1",
    "jaxhighway/roundabout-generic-v0": "roundabout-generic-v0",
    "jaxhighway/roundabout-generic-v1": "roundabout-generic-v1",
    "jaxhighway/exit-v0": "exit-v0",
    "jaxhighway/exit-v1": "exit-v1",
    "jaxhighway/two-way-v0": "two-way-v0",
    "jaxhighway/u-turn-v0": "u-turn-v0",
    "jaxhighway/u-turn-v1": "u-turn-v1",
}

_LAZY = {
    "JaxHighwayEnv": "gymnasium_env",
    "JaxHighwayVectorEnv": "gymnasium_env",
    "JaxHighwayVecEnv": "sb3",
    "JaxHighwayParallelEnv": "pettingzoo_env",
    "JaxMARLHighway": "jaxmarl",
    "GymnaxHighway": "gymnax",
    "GymnaxLegacyHighway": "gymnax",
}

__all__ = [*_LAZY, "GYMNASIUM_IDS", "register_envs"]


def register_envs() -> None:
    """Register the Gymnasium ids (idempotent; cheap: entry points are strings)."""
    for gym_id, env_id in GYMNASIUM_IDS.items():
        if gym_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=gym_id,
            entry_point="jaxhighway.adapters.gymnasium_env:JaxHighwayEnv",
            vector_entry_point="jaxhighway.adapters.gymnasium_env:JaxHighwayVectorEnv",
            kwargs={"env_id": env_id},
        )


def __getattr__(name: str):
    if name in _LAZY:
        module = importlib.import_module(f"jaxhighway.adapters.{_LAZY[name]}")
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


register_envs()
