"""pytest configuration for the core-simulator suite.

The session runs with `jax_enable_x64` OFF (the library default). Tests that need float64
(every comparison against highway-env) take the `x64` fixture, or use `helpers.x64()`,
which turns it on for the duration of the test only; they build their envs, params and
arrays inside it.

Compiled programs are shared between the test processes of one run (pytest-xdist's
workers, and the scripts the tests start) through a JAX persistent compilation cache in a
fresh temporary directory, made when the run starts and deleted when it ends: a program
several tests build (the same env config stepped the same way) compiles once per run, not
once per test. Nothing carries over from one run to the next.
"""

import os
import shutil
import sys
import tempfile

import jax
import pytest

sys.path.insert(0, os.path.dirname(__file__))

import helpers  # noqa: E402

# Programs that take under a second to compile (eager ops, small kernels) are cheaper to
# compile again than to write and read back.
_CACHE_MIN_COMPILE_S = "1.0"
_RUN_CACHE = "JAXHIGHWAY_TESTS_XLA_CACHE"  # set by the run's first process, read by the rest


def pytest_configure(config):
    cache_dir = os.environ.get(_RUN_CACHE)
    if cache_dir is None:  # the run's first process (xdist's controller, or the only one)
        cache_dir = tempfile.mkdtemp(prefix="jaxhighway-tests-xla-cache-")
        config._jaxhighway_cache_dir = cache_dir  # deleted in pytest_unconfigure
    # Workers and the scripts the tests start read these at their jax import; this
    # process imported jax already (helpers), so its config is set directly.
    os.environ.update(
        {
            _RUN_CACHE: cache_dir,
            "JAX_COMPILATION_CACHE_DIR": cache_dir,
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": _CACHE_MIN_COMPILE_S,
        }
    )
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(_CACHE_MIN_COMPILE_S))


def pytest_unconfigure(config):
    cache_dir = getattr(config, "_jaxhighway_cache_dir", None)
    if cache_dir is not None:
        for name in (
            _RUN_CACHE,
            "JAX_COMPILATION_CACHE_DIR",
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
        ):
            os.environ.pop(name, None)
        shutil.rmtree(cache_dir, ignore_errors=True)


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
