"""The float32 differences listed in parity/DIVERGENCES.md (item 4), shown as they are:
highway-env sums time and the IDM timer in float64; jaxhighway's float32 mode sums in
float32, so a threshold on the sum can fall one step (or frame) earlier."""

import helpers as H
import jax
import jax.numpy as jnp

import jaxhighway


def float64_sum_until(period: float, limit: float) -> int:
    """Steps of highway-env's float64 `t += period` until t >= limit (or > for timers)."""
    t, steps = 0.0, 0
    while t < limit:
        t, steps = t + period, steps + 1
    return steps


def test_float32_time_limit_can_come_one_step_early():
    """At 5 Hz and 30 s, highway-env's float64 time reaches 30 after 151 steps; float32's
    after 150 (in x64 jaxhighway counts 151, as highway-env)."""
    config = {"policy_frequency": 5, "duration": 30, "vehicles_count": 0}
    _, params = jaxhighway.make("highway-fast-v0", config)
    assert int(params.max_steps_in_episode) == 150
    with H.x64():
        _, params = jaxhighway.make("highway-fast-v0", config)
        assert int(params.max_steps_in_episode) == float64_sum_until(1 / 5, 30) == 151


def test_float32_lane_change_timer_can_fire_one_frame_early():
    """At 10 Hz the IDM timer gains 10 x 0.1 per second, summed as `_frames` sums it
    (`timer + dt`, dt the Python float 1 / simulation_frequency): 1.0000001 in float32,
    above the 1 s `lane_change_delay`, and 0.9999999999999999 in float64 (highway-env),
    below it; so in float32 MOBIL runs every 10 frames, in highway-env every 11."""
    env, _ = jaxhighway.make("highway-fast-v0", {"simulation_frequency": 10})
    dt = env.env_config.dt
    sums = {}
    for name in ("float32", "x64"):
        with H.precision(name):
            add = jax.jit(lambda t: jax.lax.fori_loop(0, 10, lambda _, t: t + dt, t))
            sums[name] = float(add(jnp.zeros(())))
    highway_env_sum = sum([dt] * 10)  # Python floats: highway-env's float64 timer
    assert sums["float32"] > 1 > sums["x64"] == highway_env_sum
