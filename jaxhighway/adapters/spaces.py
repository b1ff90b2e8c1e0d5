"""Minimal gymnax-style spaces (`sample(key)`, `contains(x)`) for the functional adapters,
so that neither gymnax nor JaxMARL is a dependency.

The gymnax and JaxMARL adapters use their library's own `Box` and `Discrete` when it is
installed (clients check `isinstance` against those) and these otherwise; they take the
same constructor arguments (`Discrete(n)`, `Box(low, high, shape, dtype)`) and have the
same attributes.
"""

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array


class Discrete:
    """Integers {0, ..., n - 1}."""

    def __init__(self, n: int, dtype=jnp.int32):
        self.n = int(n)
        self.shape: tuple[int, ...] = ()
        self.dtype = dtype

    def sample(self, key: Array) -> Array:
        return jax.random.randint(key, self.shape, 0, self.n, dtype=self.dtype)

    def contains(self, x: Array) -> Array:
        x = jnp.asarray(x)
        return jnp.issubdtype(x.dtype, jnp.integer) & (x >= 0) & (x < self.n)

    def __repr__(self) -> str:
        return f"Discrete({self.n})"


class Box:
    """Arrays of `shape` with elementwise bounds `low`, `high` (may be infinite)."""

    def __init__(self, low, high, shape: tuple[int, ...], dtype=jnp.float32):
        self.low = np.broadcast_to(np.asarray(low, dtype), shape)
        self.high = np.broadcast_to(np.asarray(high, dtype), shape)
        self.shape = tuple(shape)
        self.dtype = dtype

    def sample(self, key: Array) -> Array:
        """Uniform within finite bounds, standard normal where a bound is infinite (integer
        dtypes: uniform integers in [low, high])."""
        if jnp.issubdtype(self.dtype, jnp.integer):
            high = jnp.asarray(self.high, jnp.int32) + 1
            return jax.random.randint(key, self.shape, self.low, high).astype(self.dtype)
        low, high = jnp.asarray(self.low), jnp.asarray(self.high)
        finite = jnp.isfinite(low) & jnp.isfinite(high)
        k1, k2 = jax.random.split(key)
        u = jax.random.uniform(
            k1, self.shape, self.dtype,
            jnp.where(finite, low, 0.0), jnp.where(finite, high, 1.0),
        )  # fmt: skip
        n = jax.random.normal(k2, self.shape, self.dtype)
        return jnp.where(finite, u, jnp.clip(n, low, high))

    def contains(self, x: Array) -> Array:
        x = jnp.asarray(x)
        if x.shape != self.shape:
            return jnp.asarray(False)
        return jnp.all((x >= self.low) & (x <= self.high))

    def __repr__(self) -> str:
        return f"Box({self.shape}, {np.dtype(self.dtype).name})"
