"""The mid-change abort rule resolved in parallel equals highway-env's sequential act loop."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxhighway
from jaxhighway.mobil import abort_lane_changes
from jaxhighway.scenarios.highway import build_vehicles


def sequential_abort(x, speed, lane, target, mid_change, started_target, params, in_order=True):
    """Plain-Python port of IDMVehicle.change_lane_policy's abort branch, in list order
    (or, with in_order=False, as if every vehicle saw the others' old targets)."""
    n = len(x)
    seen = list(target)  # targets as they evolve through the act loop
    abort = np.zeros(n, bool)
    d0, tau = float(params.idm.distance_wanted), float(params.idm.time_wanted)
    ab = -float(params.idm.comfort_acc_max) * float(params.idm.comfort_acc_min)
    for i in range(n):
        if mid_change[i]:
            for j in range(n):
                if j != i and lane[j] != target[i] and seen[j] == target[i]:
                    d = x[j] - x[i]
                    dv = speed[i] - speed[j]  # heading 0: projected closing speed
                    d_star = d0 + speed[i] * tau + speed[i] * dv / (2 * np.sqrt(ab))
                    if 0 < d < d_star:
                        abort[i] = True
                        break
            if in_order:
                seen[i] = lane[i] if abort[i] else target[i]
        elif in_order:
            seen[i] = started_target[i]
    return abort


def test_abort_matches_sequential_loop_on_dense_lane_changes():
    env, params = jaxhighway.make("highway-v0", {"vehicles_count": 11, "lanes_count": 3})
    rng = np.random.default_rng(0)
    fn = jax.jit(abort_lane_changes)
    flips = 0
    for _ in range(300):
        n = env.env_config.num_vehicles
        x = np.sort(rng.uniform(0, 60, n))[rng.permutation(n)]
        lane = rng.integers(0, 3, n)
        target = np.clip(lane + rng.integers(-1, 2, n), 0, 2)
        speed = rng.uniform(15, 30, n)
        v = build_vehicles(
            jnp.asarray(lane),
            jnp.asarray(x),
            jnp.asarray(speed),
            jnp.full(n, 4.0),
            params,
            env.env_config,
        ).replace(target_lane_index=jnp.asarray(target, jnp.int32))
        mid = (lane != target) & (rng.uniform(size=n) < 0.9)
        started = np.where(mid, target, np.clip(lane + rng.integers(-1, 2, n), 0, 2))
        ours = np.asarray(fn(v, jnp.asarray(mid), jnp.asarray(started, jnp.int32), params))
        ref = sequential_abort(
            np.asarray(v.position[:, 0]), np.asarray(v.speed), lane, target, mid, started, params
        )
        np.testing.assert_array_equal(ours, ref)
        # Count cases where list order matters (earlier vehicles' new targets count).
        naive = sequential_abort(
            np.asarray(v.position[:, 0]),
            np.asarray(v.speed),
            lane,
            target,
            mid,
            started,
            params,
            in_order=False,
        )
        flips += int(np.any(naive != ref))
    assert flips > 0, "the random scenarios never exercised the list-order dependency"
