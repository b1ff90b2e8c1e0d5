"""pytest configuration for the core-simulator suite.

The session runs with `jax_enable_x64` OFF (the library default). Tests that need float64
(every comparison against highway-env) take the `x64` fixture, or use `helpers.x64()`,
which turns it on for the duration of the test only; they build their envs, params and
arrays inside it.
"""

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

import helpers  # noqa: E402


@pytest.fixture
def x64():
    """Run the test with jax_enable_x64 on."""
    with helpers.x64():
        yield


@pytest.fixture(params=["float32", "x64"])
def precision(request):
    """Run the test once in float32 and once with jax_enable_x64 on; yields the name."""
    with helpers.precision(request.param):
        yield request.param
