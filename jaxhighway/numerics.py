"""NumPy's float64 rounding, for bit-exact parity with highway-env.

highway-env computes with NumPy on float64 scalars. XLA rounds a few operations
differently: its tan, arctan, arcsin and pow differ from NumPy's in the last bit for
0.1-25% of inputs, and on CPUs with FMA it contracts `a * b + c` into one rounding where
NumPy rounds twice. NumPy itself may fuse in one place: a 2-vector `np.dot` (OpenBLAS's
`ddot`) is `fma(x1, y1, x0 * y0)` on some CPUs and rounds twice on others
(`numpy_dot_rounding` probes it). Each function here takes `exact`: False gives XLA's
own (fast) operation, True NumPy's result bit for bit:

- transcendentals are computed by NumPy through `jax.pure_callback` (a host round trip
  per call; batched under `vmap`);
- `dot2` rounds as the machine's `np.dot`, with an error-free emulation of the fused
  multiply-add where it fuses, which is exact only
  while XLA itself does not contract multiply-adds: the process must start with
  `XLA_FLAGS=--xla_cpu_max_isa=AVX` (CPUs without FMA), see `fma_contraction_off`.

`HighwayEnv` passes `exact=bit_exact` (`jaxhighway.make(..., bit_exact=True)`).
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

BIT_EXACT_XLA_FLAG = "--xla_cpu_max_isa=AVX"
# `jax.jit(f, compiler_options=O0_COMPILER_OPTIONS)`: LLVM at -O0. Fast to compile, slow
# code, and fewer fused multiply-adds: none in scalar code (`fma_contraction_off`'s probe
# reads True under it), but XLA's vector loops (from ~7 elements) still fuse on FMA CPUs,
# so it is no rounding guarantee; only bit-exact mode's FMA-free process
# (BIT_EXACT_XLA_FLAG) fuses nothing. For one-off host work checked against its eager
# computation (`reset_from_highway_seed`), not for stepping.
O0_COMPILER_OPTIONS = {"xla_backend_optimization_level": 0}

# Veltkamp's splitter for float64: 2^27 + 1.
_SPLITTER = 134217729.0


def numpy_on_host(np_fn, *args: Array, out_suffix: tuple[int, ...] = ()) -> Array:
    """`np_fn(*args)` on the host, args broadcast to one shape S; the result has shape
    (*S, *out_suffix)."""
    args = jnp.broadcast_arrays(*[jnp.asarray(a) for a in args])
    shape, dtype = (*args[0].shape, *out_suffix), args[0].dtype
    if dtype != jnp.float64:
        return jax.pure_callback(
            lambda *xs: np.asarray(np_fn(*xs), dtype),
            jax.ShapeDtypeStruct(shape, dtype),
            *args,
            vmap_method="broadcast_all",
        )

    # float64 values travel as uint32 pairs both ways: JAX converts a callback's inputs
    # and outputs on XLA's thread, where a thread-local `jax.enable_x64` context is not
    # in effect, and would cut float64 to float32.
    def host(*xs):
        xs = [np.ascontiguousarray(x).view(np.float64)[..., 0] for x in xs]
        out = np.ascontiguousarray(np_fn(*xs), np.float64)
        return out.view(np.uint32).reshape(*out.shape, 2)

    bits = jax.pure_callback(
        host,
        jax.ShapeDtypeStruct((*shape, 2), jnp.uint32),
        *[jax.lax.bitcast_convert_type(a, jnp.uint32) for a in args],
        vmap_method="broadcast_all",
    )
    return jax.lax.bitcast_convert_type(bits, jnp.float64)


def elementwise(fn, *args: Array, exact: bool = False) -> Array:
    """`fn(xp, *args)`, an elementwise formula written against an array namespace `xp`.

    `xp` is `jax.numpy`, or with `exact` NumPy, evaluated on the host in one
    `pure_callback` (so a chain such as `arctan(2 tan(arcsin(x)))` costs one round trip
    and rounds exactly as highway-env's NumPy expression).
    """
    if exact:
        return numpy_on_host(lambda *xs: fn(np, *xs), *args)
    return fn(jnp, *args)


def arcsin(x: Array, exact: bool = False) -> Array:
    """arcsin(x), NumPy's float64 result when `exact`."""
    return elementwise(lambda xp, x: xp.arcsin(x), x, exact=exact)


def power(x: Array, y: Array, exact: bool = False) -> Array:
    """x ** y for x >= 0 and a float exponent y > 0, NumPy's float64 result when `exact`.

    Otherwise exp(y log x) (0 at x = 0), a few ulp from x ** y for the IDM's |y log x|
    of a few units: XLA:CPU's pow is ~5x slower than its exp and log.
    """
    if exact:
        return elementwise(lambda xp, x, y: xp.power(x, y), x, y, exact=True)
    return jnp.exp(y * jnp.log(x))


def scalar_square(x: Array, exact: bool = False) -> Array:
    """x ** 2; with `exact`, as a NumPy float64 scalar's `x ** 2` rounds it: the C
    library's pow, which is not correctly rounded (it differs from x * x in the last bit
    for ~0.06% of speeds), where `np.power` on arrays computes x * x."""
    if exact:
        return numpy_on_host(np.frompyfunc(lambda a: math.pow(a, 2.0), 1, 1), x)
    return x * x


def _two_product(a: Array, b: Array) -> tuple[Array, Array]:
    """(p, e) with p = fl(a b) and p + e = a b exactly (Dekker; no FMA, no overflow)."""
    p = a * b
    t = _SPLITTER * a
    a_hi = t - (t - a)
    a_lo = a - a_hi
    t = _SPLITTER * b
    b_hi = t - (t - b)
    b_lo = b - b_hi
    e = ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo
    return p, e


def _two_sum(a: Array, b: Array) -> tuple[Array, Array]:
    """(s, e) with s = fl(a + b) and s + e = a + b exactly (Knuth)."""
    s = a + b
    bb = s - a
    e = (a - (s - bb)) + (b - bb)
    return s, e


def fma(a: Array, b: Array, c: Array) -> Array:
    """a b + c rounded once, emulated without an FMA instruction.

    The product and the sum are split exactly into double-doubles; the one final
    rounding can differ from a true FMA only when the discarded low part sits within
    ~2^-53 of a rounding tie (never seen in the 10^6-sample test). Exact only while
    XLA does not contract multiply-adds itself (see `fma_contraction_off`).
    """
    p, e = _two_product(a, b)
    s, t = _two_sum(c, p)
    return s + (t + e)


@functools.cache
def numpy_dot_rounding() -> str:
    """How this machine's NumPy rounds a 2-vector `np.dot` (OpenBLAS's `ddot`, whose
    kernel is picked for the CPU at run time): "fma10" = fma(x1, y1, x0 y0) (seen on
    AVX-512 Xeons), "fma01" = fma(x0, y0, x1 y1), or "plain" = x0 y0 + x1 y1 rounded
    twice (seen on AVX2 EPYCs).

    Probed with 2-vectors whose products are inexact: (1 + 2^-30)(1 - 2^-30) - 1 is
    -2^-60 fused and 0 rounded twice.
    """
    u = 2.0**-30
    first = float(np.dot(np.array([1 + u, 1.0]), np.array([1 - u, -1.0])))
    second = float(np.dot(np.array([1.0, 1 + u]), np.array([-1.0, 1 - u])))
    if first == 0.0 and second != 0.0:
        return "fma10"
    if first != 0.0 and second == 0.0:
        return "fma01"
    return "plain"


def two_products(x0: Array, y0: Array, x1: Array, y1: Array, mode: str) -> Array:
    """x0 y0 + x1 y1 rounded as `mode` names it: "fma01" = fma(x0, y0, x1 y1), "fma10" =
    fma(x1, y1, x0 y0), "plain" = each product and the sum rounded (the probes' names)."""
    if mode == "fma01":
        return fma(x0, y0, x1 * y1)
    if mode == "fma10":
        return fma(x1, y1, x0 * y0)
    return x0 * y0 + x1 * y1


def dot2(x0: Array, x1: Array, y0: Array, y1: Array, exact: bool = False) -> Array:
    """x0 y0 + x1 y1; with `exact`, rounded as this machine's NumPy rounds a 2-vector
    `np.dot` (`numpy_dot_rounding`), whose sum starts from +0.0 (BLAS's accumulator): a
    zero result is +0.0, never -0.0 (which decides the sign of an infinity divided by it,
    as in highway-env's ray-rectangle test)."""
    if not exact:
        return two_products(x0, y0, x1, y1, "plain")
    total = two_products(x0, y0, x1, y1, numpy_dot_rounding())
    return jnp.where(total == 0, jnp.zeros((), total.dtype), total)


@functools.cache
def numpy_dot3_rounding() -> str:
    """How this machine's NumPy rounds a 3-vector `np.dot`: "plain" = (x0 y0 + x1 y1) +
    x2 y2, each operation rounded (seen on AVX2 EPYCs), or "fma" = fma(x2, y2, fma(x1, y1,
    x0 y0)) (OpenBLAS's scalar tail loop compiled with FMA).

    Probed on 256 seeded random 3-vectors against both formulas in NumPy; a machine that
    matches neither cannot run bit-exact linear traffic models.
    """
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(256, 3)) * 10, rng.normal(size=(256, 3))
    dots = np.array([np.dot(a, b) for a, b in zip(x, y, strict=True)])
    p = x * y
    if np.array_equal(dots, (p[:, 0] + p[:, 1]) + p[:, 2]):
        return "plain"
    fused = np.asarray(fma(x[:, 2], y[:, 2], fma(x[:, 1], y[:, 1], p[:, 0])))
    if np.array_equal(dots, fused):
        return "fma"
    raise RuntimeError("this machine's 3-vector np.dot rounds in an unknown way")


def dot3(x0, x1, x2, y0, y1, y2, exact: bool = False) -> Array:
    """x0 y0 + x1 y1 + x2 y2; with `exact`, rounded as this machine's NumPy rounds a
    3-vector `np.dot` (`numpy_dot3_rounding`)."""
    if exact and numpy_dot3_rounding() == "fma":
        return fma(x2, y2, fma(x1, y1, x0 * y0))
    return (x0 * y0 + x1 * y1) + x2 * y2


@functools.cache
def fma_contraction_off() -> bool:
    """True when this process's XLA rounds `a * b + c` twice, as NumPy does.

    Probed on the default backend with inputs whose product is inexact:
    (1 + 2^-30)(1 - 2^-30) - 1 is -2^-60 fused and 0 rounded twice. XLA reads
    `XLA_FLAGS` once, when the backend starts, so the flag must be set before JAX
    first runs anything.
    """
    u = 2.0**-30
    a = jnp.asarray([1 + u], jnp.float64)
    b = jnp.asarray([1 - u], jnp.float64)
    c = jnp.asarray([-1.0], jnp.float64)
    return float(jax.jit(lambda a, b, c: a * b + c)(a, b, c)[0]) == 0.0


@functools.cache
def numpy_matvec_rounding() -> str:
    """How this machine's NumPy rounds a row of a 2 x 2 matrix-vector product `M @ p`
    (OpenBLAS's `dgemv`, not `ddot`: the two may differ on one machine): "fma01" =
    fma(m0, p0, m1 p1) (seen on AVX2 EPYCs), "fma10" = fma(m1, p1, m0 p0), or "plain" =
    m0 p0 + m1 p1 rounded twice.

    Probed as `numpy_dot_rounding`, on both rows of one product.
    """
    u = 2.0**-30
    # Each row's product is inexact on one column: -2^-60 where that column is fused.
    on_0 = np.array([[1 + u, 1.0], [1 + u, 1.0]]) @ np.array([1 - u, -1.0])
    on_1 = np.array([[1.0, 1 + u], [1.0, 1 + u]]) @ np.array([-1.0, 1 - u])
    fused_0, fused_1 = tuple(on_0 != 0.0), tuple(on_1 != 0.0)
    if fused_0 == (True, True) and fused_1 == (False, False):
        return "fma01"
    if fused_0 == (False, False) and fused_1 == (True, True):
        return "fma10"
    if fused_0 == fused_1 == (False, False):
        return "plain"
    raise RuntimeError("this machine's 2 x 2 NumPy matmul rounds in an unknown way")


def matvec2(m0: Array, m1: Array, p0: Array, p1: Array, exact: bool = False) -> Array:
    """One row (m0, m1) of a 2 x 2 `np.array(M) @ p`, m0 p0 + m1 p1; with `exact`,
    rounded as this machine's NumPy matmul rounds it (`numpy_matvec_rounding`)."""
    return two_products(m0, p0, m1, p1, numpy_matvec_rounding() if exact else "plain")


@functools.cache
def numpy_matmul_rounding() -> str:
    """How this machine's NumPy rounds an entry of a small matrix-matrix product (2 x 2
    @ 2 x 4, OpenBLAS's `dgemm`, as `utils.rect_corners` computes): "plain" (m0 p0 + m1 p1
    rounded twice, seen on AVX2 EPYCs), "fma01" = fma(m0, p0, m1 p1) or "fma10" =
    fma(m1, p1, m0 p0). Probed as `numpy_matvec_rounding`."""
    u = 2.0**-30
    ones = np.ones((2, 4))
    on_0 = np.array([[1 + u, 1.0], [1 + u, 1.0]]) @ np.array([[1 - u] * 4, [-1.0] * 4])
    on_1 = np.array([[1.0, 1 + u], [1.0, 1 + u]]) @ np.array([[-1.0] * 4, [1 - u] * 4])
    fused_0, fused_1 = bool((on_0 != 0).all()), bool((on_1 != 0).all())
    if (on_0 == 0).all() and (on_1 == 0).all():
        return "plain"
    if fused_0 and (on_1 == 0 * ones).all():
        return "fma01"
    if fused_1 and (on_0 == 0 * ones).all():
        return "fma10"
    raise RuntimeError("this machine's small NumPy matmul rounds in an unknown way")


def matmul2(m0: Array, m1: Array, p0: Array, p1: Array, exact: bool = False) -> Array:
    """An entry m0 p0 + m1 p1 of a small NumPy matrix-matrix product; with `exact`,
    rounded as this machine's NumPy rounds it (`numpy_matmul_rounding`)."""
    return two_products(m0, p0, m1, p1, numpy_matmul_rounding() if exact else "plain")
