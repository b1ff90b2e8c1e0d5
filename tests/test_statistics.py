"""Fast subset of the statistical parity runs (`python -m parity.statistics`,
`python -m parity.reset_statistics`): float32 vs float64 episode statistics on
highway-fast-v0, and the `jax.random` reset vs real highway-env resets, each with a check
that the same tests reject a small, deliberate change of the distribution (power).

Seeds are fixed, so the outcomes are deterministic; thresholds are p > 1e-3 on every
inferential test of a family (~10-15 tests each).
"""

import functools

import pytest

from parity import reset_statistics as rs
from parity import statistics as st

pytestmark = pytest.mark.parity

EPISODES = 256
RESET_SEEDS = 250
RESETS = 3000


@functools.cache
def fast_runs():
    """f32, f64-paired and f64 runs of 256 highway-fast-v0 episodes (random actions)."""
    env_id, config = st.CONFIGS["highway-fast-v0"]
    metrics, _ = st.run_jax(env_id, config, EPISODES, EPISODES, seed=0, log=lambda _: None)
    return metrics


@pytest.mark.slow  # moved out of the default suite (its time budget); run with -m slow
def test_float32_episode_statistics_match_float64():
    m = fast_runs()
    ind = st.independent_tests(m["f32"], m["f64"], reps=500)
    p = st.min_p(ind)
    assert p > 1e-3, f"float32 vs float64 (independent samples): smallest p={p:.3g}: {ind}"
    par = st.paired_tests(m["f32"], m["f64_paired"])
    assert par["crashed"]["p_mcnemar_exact"] > 1e-3, par["crashed"]
    # Same initial state and actions: float32 rarely changes a discrete outcome.
    assert par["same_all"] >= 0.95, par
    assert abs(par["mean_speed"]["diff"]) < 1e-3, par["mean_speed"]


@pytest.mark.slow  # the default suite's time budget: a power check of the tests themselves
def test_episode_statistics_detect_a_density_change():
    """Denser traffic (vehicles_density 1.5 instead of 1) must be rejected by the same tests."""
    env_id, config = st.CONFIGS["highway-fast-v0"]
    dense, _ = st.run_jax(
        env_id,
        config,
        EPISODES,
        EPISODES,
        seed=1,
        log=lambda _: None,
        runs=("f32",),
        overrides={"vehicles_density": 1.5},
    )
    ind = st.independent_tests(dense["f32"], fast_runs()["f64"], reps=500)
    assert ind["mean_headway"]["p_ks"] < 1e-3, ind["mean_headway"]
    assert st.min_p(ind) < 1e-6, st.min_p(ind)


@functools.cache
def highway_env_resets(name):
    env_id, config = rs.CONFIGS[name]
    return rs.highway_env_resets(env_id, config, RESET_SEEDS, log=lambda _: None)[0]


@pytest.mark.parametrize("name", [
    "highway-v0",
    pytest.param("multi-agent", marks=pytest.mark.slow),  # the default suite's budget
    pytest.param("3-lanes-dense", marks=pytest.mark.slow),
])  # fmt: skip
def test_jax_random_reset_matches_highway_env_resets(name):
    """Gaps, speeds, DELTA, timers, lanes, ego x and headway: two-sample KS / chi-square of
    float32 `jax.random` resets against real highway-env resets (highway-fast-v0 in float64:
    tests/test_env.py::test_reset_distribution_matches_highway_env_resets)."""
    env_id, config = rs.CONFIGS[name]
    ours = rs.jax_resets(env_id, config, RESETS, seed=3, x64=False)
    tests = rs.compare(ours, highway_env_resets(name))
    bad = {k: t["p"] for k, t in tests.items() if not t.get("descriptive") and t["p"] <= 1e-3}
    assert not bad, f"{name}: statistics differing from highway-env's resets (p): {bad}"
    if name == "3-lanes-dense":
        assert tests["ego_lane"] == {"test": "constant", "value_a": 1, "value_b": 1, "p": 1.0}


def test_reset_tests_detect_a_five_percent_density_change():
    env_id, config = rs.CONFIGS["highway-v0"]
    ours = rs.jax_resets(
        env_id, config, RESETS, seed=4, x64=False, overrides={"vehicles_density": 1.05}
    )
    tests = rs.compare(ours, highway_env_resets("highway-v0"))
    assert tests["traffic_gap"]["p"] < 1e-6, tests["traffic_gap"]
    assert tests["last_x"]["p"] < 1e-6, tests["last_x"]
    # ...and leaves the statistics that do not depend on the density alone.
    for k in ("traffic_speed", "traffic_delta", "traffic_lane"):
        assert tests[k]["p"] > 1e-3, (k, tests[k])
