"""`make`: build an env from a highway-env id and config dict."""

from typing import Any

import jax

from jaxhighway.config import resolve_config
from jaxhighway.env import Env
from jaxhighway.numerics import BIT_EXACT_XLA_FLAG, fma_contraction_off
from jaxhighway.params import EnvParams
from jaxhighway.scenarios import scenario_of


def make(
    env_id: str,
    config: dict[str, Any] | None = None,
    checked: bool = False,
    bit_exact: bool = False,
) -> tuple[Env, EnvParams]:
    """Create an environment and its default parameters.

    Args:
        env_id: one of `jaxhighway.ENV_IDS` (highway-env's ids: "highway-v0",
            "highway-fast-v0", "merge-v0", ...).
        config: highway-env config keys (same names, defaults and meanings), plus
            jaxhighway's `multi_agent_termination` ("agent_0", "any", "all").
        checked: if True, `env.step` raises on a bad action (an id that is not an
            integer in range), also inside the caller's jit through a host callback
            (slower; for debugging).
        bit_exact: if True, compute as highway-env's NumPy code rounds, so that float64
            trajectories equal highway-env's bit for bit (`jaxhighway.numerics`): NumPy
            transcendentals through host callbacks and FMA-free arithmetic. Needs float64
            (`jax_enable_x64`), the CPU backend and a process started with
            `XLA_FLAGS=--xla_cpu_max_isa=AVX`; several times slower. For parity checks.

    Returns:
        (env, params): `params` is a pytree that can be changed or vmapped.

    Raises:
        ValueError: unknown id or key, a value outside its allowed range, or
            `bit_exact` without its requirements.
        NotImplementedError: an observation/action type or option not supported yet.
    """
    resolved = resolve_config(env_id, config)
    if bit_exact:
        check_bit_exact_supported()
    env, params = scenario_of(env_id).build(env_id, resolved, checked, bit_exact)
    if env.env_config.obs_type == "GrayscaleObservation":
        from jaxhighway.grayscale import GrayscaleEnv

        env = GrayscaleEnv(env)
    return env, params


def check_bit_exact_supported() -> None:
    """Raise ValueError unless this process can run `bit_exact=True` envs."""
    if not jax.config.jax_enable_x64:
        raise ValueError(
            "bit_exact=True needs float64: call "
            'jax.config.update("jax_enable_x64", True) before creating any array'
        )
    if jax.default_backend() != "cpu":
        raise ValueError(
            f"bit_exact=True needs the CPU backend (default backend: {jax.default_backend()!r})"
        )
    if not fma_contraction_off():
        raise ValueError(
            "bit_exact=True needs XLA without FMA contraction: start the process with "
            f"XLA_FLAGS={BIT_EXACT_XLA_FLAG} (XLA reads it once, before the first "
            "computation)"
        )
