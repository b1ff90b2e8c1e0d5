"""`make`: build an env from a highway-env id and config dict."""

from typing import Any

from jaxhighway.env import HighwayEnv
from jaxhighway.params import EnvParams, build, resolve_config


def make(
    env_id: str, config: dict[str, Any] | None = None, checked: bool = False
) -> tuple[HighwayEnv, EnvParams]:
    """Create an environment and its default parameters.

    Args:
        env_id: "highway-v0" or "highway-fast-v0".
        config: highway-env config keys (same names, defaults and meanings), plus
            jaxhighway's `multi_agent_termination` ("agent_0", "any", "all").
        checked: if True, `env.step` raises on out-of-range actions and on collision
            pair overflow (slower; for debugging).

    Returns:
        (env, params): `params` is a pytree that can be changed or vmapped.

    Raises:
        ValueError: unknown id or key, or a value outside its allowed range.
        NotImplementedError: an observation/action type or option not supported yet.
    """
    resolved = resolve_config(env_id, config)
    env_config, params = build(env_id, resolved)
    return HighwayEnv(env_config, resolved, checked=checked), params
