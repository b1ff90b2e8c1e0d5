"""NumPy-rounding helpers of `bit_exact` mode that hold in any process (the FMA emulation
needs an FMA-free XLA and is tested in a subprocess by tests/test_bit_exact.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway
from jaxhighway import numerics
from jaxhighway.utils import divide


@pytest.mark.parametrize("name", ["tan", "arctan", "arcsin"])
def test_transcendentals_equal_numpy_bitwise(x64, name):
    x = np.random.default_rng(0).uniform(-1, 1, 20_000)
    fn = jax.jit(lambda x: numerics.elementwise(lambda xp, x: getattr(xp, name)(x), x, exact=True))
    np.testing.assert_array_equal(np.asarray(fn(x)), getattr(np, name)(x))
    # (XLA's own differs from NumPy's on some inputs on some CPUs, which is why `exact`
    # exists; which functions differ depends on the machine's NumPy kernels.)


def test_dot2_rounds_as_numpy_dot(x64):
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(2, 20_000)) * 50, rng.normal(size=(2, 20_000))
    want = np.array([np.dot(x[:, k], y[:, k]) for k in range(x.shape[1])])
    ours = jax.jit(lambda x, y: numerics.dot2(x[0], x[1], y[0], y[1], exact=True))(x, y)
    if numerics.fma_contraction_off():  # else XLA fuses the plain sum itself
        np.testing.assert_array_equal(np.asarray(ours), want)
    assert numerics.numpy_dot_rounding() in ("plain", "fma10", "fma01")


def test_dot2_zero_is_positive_as_numpy_dot(x64):
    """np.dot sums from +0.0 (BLAS's accumulator), so (0, -60) . (-1, 0) is +0.0 where
    0 * -1 + -60 * 0 is -0.0; highway-env's ray-rectangle test divides by it."""
    x, y = np.array([0.0, -60.0]), np.array([-1.0, 0.0])
    assert not np.signbit(np.dot(x, y)) and np.signbit(x[0] * y[0] + x[1] * y[1])
    ours = jax.jit(lambda a, b: numerics.dot2(a[0], a[1], b[0], b[1], True))(x, y)
    assert float(ours) == 0.0 and not np.signbit(np.asarray(ours))


def test_elementwise_chain_is_one_numpy_expression(x64):
    x = np.random.default_rng(3).uniform(-1, 1, 5_000)

    def chain(xp, x):
        return xp.arctan(2 * xp.tan(xp.arcsin(x)))

    ours = jax.jit(lambda x: numerics.elementwise(chain, x, exact=True))(x)
    np.testing.assert_array_equal(np.asarray(ours), chain(np, x))
    jaxpr = jax.make_jaxpr(lambda x: numerics.elementwise(chain, x, exact=True))(x)
    assert str(jaxpr).count("pure_callback") == 1
    default = jax.jit(lambda x: numerics.elementwise(chain, x))(x)
    np.testing.assert_allclose(np.asarray(default), chain(np, x), rtol=1e-14)


def test_power_equals_numpy_under_vmap_and_scan(x64):
    rng = np.random.default_rng(1)
    x, y = rng.uniform(0, 1.5, (8, 300)), rng.uniform(3.5, 4.5, 300)

    def f(x):  # broadcast exponent, inside a scan, under vmap
        def body(c, _):
            return c, numerics.power(x, y, exact=True)

        return jax.lax.scan(body, 0, None, length=2)[1][-1]

    np.testing.assert_array_equal(np.asarray(jax.jit(jax.vmap(f))(x)), np.power(x, y))


def test_exact_callbacks_keep_float32(x64):
    x = jnp.linspace(-0.5, 0.5, 7, dtype=jnp.float32)
    assert numerics.arcsin(x, exact=True).dtype == jnp.float32


def test_divide_is_ieee_division(x64):
    rng = np.random.default_rng(2)
    x = rng.uniform(-30, 30, 50_000)
    y = float(2 * np.sqrt(15.0))
    np.testing.assert_array_equal(np.asarray(jax.jit(lambda x: divide(x, 2.5))(x)), x / 2.5)
    by_arg = jax.jit(jax.vmap(divide, (0, None)))(x, y)
    np.testing.assert_array_equal(np.asarray(by_arg), x / y)
    # Without it XLA multiplies by the rounded reciprocal.
    assert np.any(np.asarray(jax.jit(lambda x: x / 2.5)(x)) != x / 2.5)


def test_dot2_default_is_plain_sum():
    a, b, c, d = (jnp.float32(v) for v in (1.5, -2.0, 0.25, 3.0))
    assert numerics.dot2(a, b, c, d) == 1.5 * 0.25 + -2.0 * 3.0


def test_bit_exact_refused_without_float64():
    with pytest.raises(ValueError, match="jax_enable_x64"):
        jaxhighway.make("highway-v0", bit_exact=True)


def test_bit_exact_refused_with_fma_contraction(x64):
    if numerics.fma_contraction_off():
        pytest.skip("this process runs XLA without FMA contraction (XLA_FLAGS or CPU)")
    with pytest.raises(ValueError, match="XLA_FLAGS=--xla_cpu_max_isa=AVX"):
        jaxhighway.make("highway-v0", bit_exact=True)
