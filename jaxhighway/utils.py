"""Elementwise helpers. Port of highway_env/utils.py (highway-env 1.12.1)."""

import functools

import jax
import jax.numpy as jnp
from jax import Array


def float_dtype() -> jnp.dtype:
    """The simulator's float dtype: float64 when `jax_enable_x64` is on, else float32."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


@functools.cache
def cpu_has_avx512() -> bool:
    """Whether this machine's CPU has AVX-512 (read from /proc/cpuinfo; False elsewhere)."""
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx512f" in line for line in f)
    except OSError:
        return False


def compiler_options() -> dict[str, bool | int] | None:
    """XLA options for jitting code that steps jaxhighway envs (pass to `jax.jit`).

    On CPU:
    - XLA's newer fusion emitters are off: they made the simulator's earlier per-frame
      kernels ~40% slower for highway-v0 (2,890 vs 4,100 env-steps/s at 1024 envs on 2
      cores); with the current kernels they are ~5% slower.
    - On CPUs with AVX-512, 512-bit vectors are preferred (XLA's default is 256): the
      frame loop's elementwise kernels ran ~7% faster on the 2-core dev Xeon (one core,
      alternating runs: ~341-354 vs ~364 ms for 512 envs x 2 steps).

    float64 results are the same bits either way (checked on 64-env rollouts of the three
    benchmark setups); float32 ones differ in the last bit at some steps with the vector
    width, as between any two CPUs with different vector units. None on other backends.
    Call it after choosing the platform: it initialises the default backend.
    """
    if jax.default_backend() != "cpu":
        return None
    options: dict[str, bool | int] = {"xla_cpu_use_fusion_emitters": False}
    if cpu_has_avx512():
        options["xla_cpu_prefer_vector_width"] = 512
    return options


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


def wrap_to_pi(x: Array, exact: bool = False) -> Array:
    """Wrap an angle to [-pi, pi) with a floor modulo.

    With `exact`, NumPy's `(x + pi) % (2 pi) - pi` (XLA's remainder, bitwise NumPy's).
    Otherwise without XLA:CPU's remainder (~15 ns per element, ~10x this): for |x| < 3 pi
    (every heading the simulator meets) NumPy's own steps, y = x + pi shifted by at most
    one period, bit for bit; beyond, y - 2 pi floor(y / 2 pi), within a few ulp.

    Source: highway_env/utils.py::wrap_to_pi
    """
    period = 2 * jnp.pi
    if exact:
        return jnp.mod(x + jnp.pi, period) - jnp.pi
    # The barriers stop XLA from folding (x + pi) - 2 pi into x - pi, which rounds
    # differently.
    y = jax.lax.optimization_barrier(x + jnp.pi)
    near = jnp.where(y < 0, y + period, jnp.where(y >= period, y - period, y))
    far = y - period * jnp.floor(y * (1 / period))
    wrapped = jnp.where((y >= -period) & (y < 2 * period), near, far)
    return jax.lax.optimization_barrier(wrapped) - jnp.pi
