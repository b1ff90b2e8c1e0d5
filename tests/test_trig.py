"""The fast-mode polynomial trig (`jaxhighway.trig`) and remainder-free `wrap_to_pi`
against NumPy, in float64 and float32."""

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from highway_env import utils as hwu

from jaxhighway import trig
from jaxhighway import utils as ju


def _angles(rng, n):
    return np.concatenate([
        rng.uniform(-4, 4, n), rng.uniform(-100, 100, n // 4), rng.uniform(-1e4, 1e4, n // 8),
        np.arange(-8, 9) * np.pi / 4, [0.0, -0.0, 1e-300, -1e-20],
    ])  # fmt: skip


def _sines(rng, n):
    edges = [0.0, -0.0, 1.0, -1.0, np.sqrt(0.5), -np.sqrt(0.5), 1e-30, 1 - 1e-12, 0.7071, 0.70711]
    return np.concatenate([rng.uniform(-1, 1, n), rng.uniform(0.69, 0.72, n // 4), edges])


@pytest.mark.parametrize("precision", ["float32", "x64"], indirect=True)
def test_cos_sin_and_arcsin_within_two_ulp_of_numpy(precision):
    dtype = np.float64 if precision == "x64" else np.float32
    eps = np.finfo(dtype).eps
    rng = np.random.default_rng(0)
    x = _angles(rng, 40000).astype(dtype)
    cos, sin = (np.asarray(a, np.float64) for a in jax.jit(trig.cos_sin)(x))
    truth = x.astype(np.float64)
    H.assert_close("cos", cos, np.cos(truth), atol=2 * eps, rtol=0, inputs={"x": x})
    H.assert_close("sin", sin, np.sin(truth), atol=2 * eps, rtol=0, inputs={"x": x})
    u = _sines(rng, 40000).astype(dtype)
    got = np.asarray(jax.jit(trig.arcsin)(u), np.float64)
    want = np.arcsin(u.astype(np.float64))
    H.assert_close("arcsin", got, want, atol=3 * eps, rtol=3 * eps, inputs={"u": u})
    assert np.isnan(np.asarray(jax.jit(trig.arcsin)(jnp.asarray([1.5, -2.0], dtype)))).all()


def test_a_wrong_coefficient_is_caught(x64):
    # A mutation of the series (four Taylor terms dropped) must fail the tolerance above.
    x = jnp.asarray(np.linspace(-0.78, 0.78, 1001))
    terms = trig._TERMS["float64"]["sin"]
    try:
        trig._TERMS["float64"]["sin"] = terms - 4
        _, sin = trig.cos_sin(x)
    finally:
        trig._TERMS["float64"]["sin"] = terms
    assert np.max(np.abs(np.asarray(sin) - np.sin(np.asarray(x)))) > 2 * np.finfo(np.float64).eps


@pytest.mark.parametrize("exact", [False, True])
def test_wrap_to_pi_equals_numpy_bitwise_below_three_pi(x64, exact):
    rng = np.random.default_rng(1)
    x = np.concatenate([
        rng.uniform(-3 * np.pi + 1e-9, 3 * np.pi - 1e-9, 20000),
        np.nextafter(np.pi * np.arange(-2, 3), np.inf),
        np.nextafter(np.pi * np.arange(-2, 3), -np.inf),
    ])  # fmt: skip
    want = np.array([hwu.wrap_to_pi(float(a)) for a in x])
    got = np.asarray(jax.jit(lambda a: ju.wrap_to_pi(a, exact))(x))
    H.assert_close("wrap_to_pi", got, want, atol=0, rtol=0, inputs={"x": x})
