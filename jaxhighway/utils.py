"""Elementwise helpers. Port of highway_env/utils.py (highway-env 1.12.1)."""

import jax
import jax.numpy as jnp
from jax import Array


def float_dtype() -> jnp.dtype:
    """The simulator's float dtype: float64 when `jax_enable_x64` is on, else float32."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def compiler_options() -> dict[str, bool] | None:
    """XLA options for jitting code that steps jaxhighway envs (pass to `jax.jit`).

    On CPU it turns off XLA's newer fusion emitters, which made the simulator's earlier
    per-frame kernels ~40% slower for highway-v0 (2,890 vs 4,100 env-steps/s at 1024
    envs on 2 cores); with the current kernels the two are within this machine's
    run-to-run noise (+-15%). Numerically neutral. None on other backends. Call it after
    choosing the platform: it initialises the default backend.
    """
    if jax.default_backend() == "cpu":
        return {"xla_cpu_use_fusion_emitters": False}
    return None


def lmap(v: Array, x: tuple, y: tuple) -> Array:
    """Linear map of `v` from range `x` to range `y`, in highway-env's operation order.

    XLA would rewrite `(v - x0) * (y1 - y0) / (x1 - x0)` as a multiply by an inexact
    reciprocal fused into the final add (so an exact 0 reads 1.5e-8 in float32); the
    optimisation barrier and the elementwise denominator keep IEEE division.

    Source: highway_env/utils.py::lmap
    """
    v = jnp.asarray(v)
    # `v * 0` makes the denominator batched like `v` under vmap (a broadcast scalar
    # would be re-exposed to the rewrite); XLA does not fold float multiplies by 0.
    num, den = jax.lax.optimization_barrier(((v - x[0]) * (y[1] - y[0]), v * 0 + (x[1] - x[0])))
    return y[0] + num / den


def divide(x: Array, y: Array | float) -> Array:
    """x / y with IEEE division, for a divisor y that is a constant or a scalar.

    XLA turns a division by a constant or by a broadcast scalar into a multiply by its
    rounded reciprocal, which differs from NumPy's x / y in the last bit for 35-50% of
    inputs. As in `lmap`, the divisor is made elementwise through `x * 0` (finite x) and
    hidden behind an optimisation barrier, so that neither XLA nor `vmap` can see that
    it is a broadcast.
    """
    x = jnp.asarray(x)
    return x / jax.lax.optimization_barrier(x * 0 + y)


def not_zero(x: Array, eps: float = 1e-2) -> Array:
    """`x` if |x| > eps, else +eps (x >= 0) or -eps (x < 0).

    Source: highway_env/utils.py::not_zero
    """
    return jnp.where(jnp.abs(x) > eps, x, jnp.where(x >= 0, eps, -eps).astype(x.dtype))


def wrap_to_pi(x: Array) -> Array:
    """Wrap an angle to [-pi, pi) with a floor modulo.

    Source: highway_env/utils.py::wrap_to_pi
    """
    return jnp.mod(x + jnp.pi, 2 * jnp.pi) - jnp.pi
