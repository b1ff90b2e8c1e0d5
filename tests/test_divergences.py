"""The float32 differences listed in parity/DIVERGENCES.md (item 4), shown as they are:
highway-env sums time and the IDM timer in float64; jaxhighway's float32 mode sums in
float32, so a threshold on the sum can fall one step (or frame) earlier."""

import helpers as H
import jax
import numpy as np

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
    """At 10 Hz the IDM timer gains 10 x 0.1 per env step: 1.0000001 in float32, above the
    1 s `lane_change_delay`, and 0.9999999999999999 in float64, below it; so in float32
    MOBIL runs every 10 frames, in highway-env every 11."""
    config = {"simulation_frequency": 10, "vehicles_count": 3}
    gains = {}
    for name in ("float32", "x64"):
        with H.precision(name):
            env, params = jaxhighway.make("highway-fast-v0", config)
            _, state = env.reset(jax.random.key(0), params)
            zero = state.replace(vehicles=state.vehicles.replace(timer=state.vehicles.timer * 0))
            _, after, *_ = env.step_env(jax.random.key(0), zero, 1, params)
            gains[name] = np.asarray(after.vehicles.timer)[1:]
    assert (gains["float32"] > 1).all() and (gains["x64"] < 1).all()
