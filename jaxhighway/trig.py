"""Polynomial sin, cos and arcsin for the simulator's fast (default) mode.

XLA:CPU evaluates `sin`, `cos` and `arcsin` at ~7-18 ns per element, against ~0.5 ns for
a multiply-add; the frame loop needs one (cos, sin) of every heading and one arcsin per
vehicle per frame. These are the textbook reductions with Taylor polynomials long enough
for the dtype (within 2 ulp of NumPy in float64 and float32, `tests/test_trig.py`), so
they agree with NumPy to rounding, not bit for bit. `bit_exact` runs never use them.
"""

import math
from fractions import Fraction

import jax.numpy as jnp
from jax import Array

# Cody-Waite split of pi / 2: the leading parts have trailing zero bits, so k * part is
# exact for the |k| = |round(x / (pi / 2))| of any heading below ~1e5 rad.
_PIO2_F64 = (1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624879595063154e-21)
_PIO2_F32 = (1.5703125, 4.837512969970703125e-4, 7.54978995489188216e-8)


def _coefficients(terms: int, kind: str) -> list[float]:
    """Taylor coefficients of sin(r)/r, cos(r) or arcsin(t)/t in powers of the square."""
    out = []
    for n in range(terms):
        if kind == "sin":
            c = Fraction((-1) ** n, math.factorial(2 * n + 1))
        elif kind == "cos":
            c = Fraction((-1) ** n, math.factorial(2 * n))
        else:  # arcsin: (2n)! / (4^n (n!)^2 (2n + 1))
            c = Fraction(math.factorial(2 * n), 4**n * math.factorial(n) ** 2 * (2 * n + 1))
        out.append(float(c))
    return out


# Enough terms that the first dropped one is below half an ulp on the reduced range:
# |r| <= pi / 4 for sin and cos, |t| <= sin(pi / 8) for arcsin.
_TERMS = {
    "float64": {"sin": 9, "cos": 9, "arcsin": 19},
    "float32": {"sin": 6, "cos": 6, "arcsin": 8},
}


def _series(square: Array, kind: str) -> Array:
    """Horner evaluation of the `kind` series in `square` (r^2 or t^2)."""
    terms = _TERMS["float64" if square.dtype == jnp.float64 else "float32"][kind]
    coefficients = _coefficients(terms, kind)
    acc = jnp.full_like(square, coefficients[-1])
    for c in reversed(coefficients[:-1]):
        acc = acc * square + c
    return acc


def cos_sin(x: Array) -> tuple[Array, Array]:
    """(cos x, sin x) of angles x [rad], (...,) each; accurate for |x| < 1e5.

    x is reduced to r in [-pi/4, pi/4] by the nearest multiple k of pi / 2, the
    polynomials give cos r and sin r, and k mod 4 picks the signs and the swap.
    """
    x = jnp.asarray(x)
    parts = _PIO2_F64 if x.dtype == jnp.float64 else _PIO2_F32
    k = jnp.round(x * (2 / math.pi))
    r = x
    for part in parts:
        r = r - k * part
    square = r * r
    sin_r = r * _series(square, "sin")
    cos_r = _series(square, "cos")
    quadrant = k.astype(jnp.int32) & 3
    swap = (quadrant & 1) == 1
    cos_x = jnp.where(swap, sin_r, cos_r)
    sin_x = jnp.where(swap, cos_r, sin_r)
    cos_x = jnp.where((quadrant == 1) | (quadrant == 2), -cos_x, cos_x)
    sin_x = jnp.where(quadrant >= 2, -sin_x, sin_x)
    return cos_x, sin_x


def arcsin(x: Array) -> Array:
    """arcsin x [rad] for x in [-1, 1] (NaN outside).

    Below |x| = 1/sqrt(2), arcsin x = 2 arcsin(x / sqrt(2 (1 + sqrt(1 - x^2)))) (half the
    angle); above, arcsin |x| = pi/2 - 2 arcsin(sqrt((1 - |x|) / 2)). Either way the
    series argument is at most sin(pi / 8), and only one series is evaluated.
    """
    x = jnp.asarray(x)
    magnitude = jnp.abs(x)
    small = magnitude <= math.sqrt(0.5)
    half_small = x / jnp.sqrt(2 * (1 + jnp.sqrt(1 - x * x)))
    half_large = jnp.sqrt((1 - magnitude) / 2)
    t = jnp.where(small, half_small, half_large)
    angle = 2 * (t * _series(t * t, "arcsin"))
    large = jnp.where(x < 0, -1, 1).astype(x.dtype) * (math.pi / 2 - angle)
    return jnp.where(small, angle, large)
