"""Traffic decisions (neighbours, MOBIL, road.act), the observation and one full frame
against highway-env's own code on random states.

Everything here runs with jax_enable_x64 on (module-wide `x64` fixture). highway-env's
functions are called on highway-env vehicles whose attributes are overwritten with random
values; the jaxhighway kernels get the same values, vmapped. Tolerance 1e-12 (abs + rel);
booleans must be equal except within 1e-9 of a decision threshold.
"""

import math

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway
from parity import from_highway_env
from parity.state_translate import vehicles_from_highway_env

pytestmark = pytest.mark.usefixtures("x64")


# =========================================================================== neighbours, MOBIL
def _randomize_road(hw, rng, x_span=(0.0, 80.0), y_jitter=1.8, tie_prob=0.05):
    """Random positions/speeds/targets on every vehicle (ego: MDP targets on its grid)."""
    u = hw.unwrapped
    road = u.road
    lanes = u.config["lanes_count"]
    xs = []
    for i, v in enumerate(road.vehicles):
        lane = int(rng.integers(lanes))
        x = (
            xs[int(rng.integers(len(xs)))]
            if xs and rng.random() < tie_prob
            else rng.uniform(*x_span)
        )
        xs.append(x)
        y = 4.0 * lane + rng.uniform(-y_jitter, y_jitter)
        H.set_vehicle(road, v, (x, y), rng.uniform(-0.1, 0.1), rng.uniform(12, 34))
        target = int(np.clip(v.lane_index[2] + rng.choice([-1, 0, 0, 1]), 0, lanes - 1))
        v.target_lane_index = H.lane_id(target)
        if i in [road.vehicles.index(c) for c in u.controlled_vehicles]:
            idx = int(rng.integers(v.target_speeds.size))
            v.speed_index = idx
            v.target_speed = float(v.target_speeds[idx])
        else:
            v.target_speed = rng.uniform(18, 30)
            v.DELTA = rng.uniform(3.5, 4.5)
            v.timer = rng.uniform(0, 2)
        v.crashed = False
        v.impact = None


def test_neighbour_vehicles():
    hw = H.make_hw("highway-v0", {"vehicles_count": 9, "lanes_count": 3})
    road = hw.unwrapped.road
    rng = np.random.default_rng(50)
    pos, lanes, want_f, want_r = [], [], [], []
    for _ in range(150):
        _randomize_road(hw, rng, tie_prob=0.2)
        for shift in (-1, 0, 1):
            q = np.array([int(np.clip(v.lane_index[2] + shift, 0, 2)) for v in road.vehicles])
            f, r = zip(  # noqa: B905
                *(
                    road.neighbour_vehicles(v, H.lane_id(k))
                    for v, k in zip(road.vehicles, q, strict=True)
                )
            )
            pos.append([v.position for v in road.vehicles])
            lanes.append(q)
            want_f.append([H.slot_of(road, x) for x in f])
            want_r.append([H.slot_of(road, x) for x in r])
    pos, lanes = np.array(pos), np.array(lanes)
    got_f, got_r = jax.jit(jax.vmap(lambda p, q: H.jh_neighbours(p, q, 3)))(pos, lanes)
    H.assert_equal(
        "neighbour front", got_f, np.array(want_f), inputs={"position": pos, "lane": lanes}
    )
    H.assert_equal(
        "neighbour rear", got_r, np.array(want_r), inputs={"position": pos, "lane": lanes}
    )


def _hw_mobil_margins(v, lane):
    """highway-env's two MOBIL decision quantities minus their thresholds."""
    road = v.road
    new_p, new_f = road.neighbour_vehicles(v, lane)
    new_f_pred = v.acceleration(ego_vehicle=new_f, front_vehicle=v)
    old_p, _ = road.neighbour_vehicles(v)
    jerk = v.acceleration(ego_vehicle=v, front_vehicle=new_p) - v.acceleration(
        ego_vehicle=v, front_vehicle=old_p
    )
    return new_f_pred + v.LANE_CHANGE_MAX_BRAKING_IMPOSED, jerk - v.LANE_CHANGE_MIN_ACC_GAIN


def test_mobil_decisions():
    """`IDMVehicle.mobil(lane)` for every traffic vehicle and side lane of random roads.
    jaxhighway's MOBIL is fed highway-env's own neighbour slots, so this checks the
    decision formula independently of the neighbour search."""
    hw = H.make_hw("highway-v0", {"vehicles_count": 7, "lanes_count": 3})
    road = hw.unwrapped.road
    env, params = jaxhighway.make("highway-v0", {"vehicles_count": 7, "lanes_count": 3})
    rng = np.random.default_rng(51)
    states, nbrs, want, near, which = [], [], [], [], []
    for _ in range(160):
        _randomize_road(hw, rng, x_span=(0.0, 70.0))
        states.append(vehicles_from_highway_env(hw))
        old = [road.neighbour_vehicles(v) for v in road.vehicles]
        per_side = []
        for side in (-1, 1):
            cand = [H.lane_id(int(np.clip(v.lane_index[2] + side, 0, 2))) for v in road.vehicles]
            pairs = [
                road.neighbour_vehicles(v, c) for v, c in zip(road.vehicles, cand, strict=True)
            ]
            cf, cr = [p[0] for p in pairs], [p[1] for p in pairs]
            per_side.append((
                [H.slot_of(road, x) for x in cf], [H.slot_of(road, x) for x in cr],
                [H.slot_of(road, o[0]) for o in old], [H.slot_of(road, o[1]) for o in old],
            ))  # fmt: skip
            w, nr, wh = [], [], []
            for i, (v, c) in enumerate(zip(road.vehicles, cand, strict=True)):
                valid = i > 0 and c != v.lane_index
                wh.append(valid)
                w.append(bool(v.mobil(c)) if valid else False)
                m = _hw_mobil_margins(v, c) if valid else (1.0, 1.0)
                nr.append(min(abs(m[0]), abs(m[1])) < 1e-9)
            want.append(w)
            near.append(nr)
            which.append(wh)
        nbrs.append(per_side)
    vehicles = H.stack_trees(states)
    nb = np.array(nbrs)  # (trials, side, 4, N)

    @jax.jit
    def f(vehicles, nb):
        return jnp.stack([
            jax.vmap(lambda v, a, b, c, d: H.jh_mobil(v, a, b, c, d, params))(
                vehicles, nb[:, s, 0], nb[:, s, 1], nb[:, s, 2], nb[:, s, 3])
            for s in range(2)
        ], axis=1)  # fmt: skip

    got = np.asarray(f(vehicles, nb)).reshape(-1, nb.shape[-1])
    want, near, which = np.array(want), np.array(near), np.array(which)
    assert 0.05 < want[which].mean() < 0.95, f"degenerate MOBIL inputs ({want[which].mean()})"
    H.assert_bools("MOBIL decision", np.where(which, got, False), want, near=near)


def test_idm_act_matches_road_act():
    """One `road.act()` (MOBIL with timers, the mid-change abort rule in list order,
    steering and the clipped IDM command) against jaxhighway's `idm_act`."""
    lanes = 3
    cfg = {"vehicles_count": 9, "lanes_count": lanes}
    hw = H.make_hw("highway-v0", cfg)
    road = hw.unwrapped.road
    env, params = jaxhighway.make("highway-v0", cfg)
    rng = np.random.default_rng(52)
    before, after_target, after_timer, steer, acc, acting = [], [], [], [], [], []
    for _ in range(250):
        _randomize_road(hw, rng, x_span=(0.0, 90.0), tie_prob=0.02)
        for v in road.vehicles[1:]:
            v.crashed = rng.random() < 0.05
            v.action = {"steering": 0.0, "acceleration": 0.0}
        before.append(vehicles_from_highway_env(hw))
        road.act()
        after_target.append([v.target_lane_index[2] for v in road.vehicles])
        after_timer.append([getattr(v, "timer", 0.0) for v in road.vehicles])
        steer.append([float(v.action["steering"]) for v in road.vehicles])
        acc.append([float(v.action["acceleration"]) for v in road.vehicles])
        acting.append([i > 0 and not v.crashed for i, v in enumerate(road.vehicles)])
    vehicles = H.stack_trees(before)
    new, g_steer, g_acc = jax.jit(jax.vmap(lambda v: H.jh_idm_act(v, params, lanes)))(vehicles)
    acting = np.array(acting)
    traffic = np.zeros_like(acting)
    traffic[:, 1:] = True
    H.assert_equal("target_lane_index after act", np.where(traffic, new.target_lane_index, 0),
                   np.where(traffic, np.array(after_target), 0))  # fmt: skip
    H.assert_close("timer after act", np.where(traffic, new.timer, 0),
                   np.where(traffic, np.array(after_timer), 0))  # fmt: skip
    H.assert_close("IDM steering", np.where(acting, g_steer, 0), np.where(acting, steer, 0))
    H.assert_close("IDM acceleration", np.where(acting, g_acc, 0), np.where(acting, acc, 0))
    changed = (np.array(after_target) != np.asarray(vehicles.target_lane_index)) & acting
    assert changed.sum() > 20, "too few lane-change decisions/aborts to be a meaningful test"


# =========================================================================== observation
OBS_CONFIGS = {
    "default": {},
    "all_features_absolute_see_behind": {
        "observation": {"type": "Kinematics",
                        "features": list(jaxhighway.config.KINEMATICS_FEATURES),
                        "absolute": True, "see_behind": True, "vehicles_count": 8, "clip": False},
    },
    "unnormalized_intentions": {
        "observation": {"type": "Kinematics", "normalize": False, "observe_intentions": True,
                        "features": ["presence", "x", "y", "vx", "vy", "heading", "cos_h",
                                     "sin_h", "cos_d", "sin_d", "long_off", "lat_off", "ang_off"]},
    },
    "custom_range_3_lanes": {
        "lanes_count": 3,
        "observation": {"type": "Kinematics", "features_range": {"x": [-100, 100], "vx": [-20, 20]},
                        "vehicles_count": 4, "features": ["presence", "vx", "x", "y"]},
    },
}  # fmt: skip


@pytest.mark.parametrize("name", list(OBS_CONFIGS))
def test_kinematics_observation(name):
    cfg = {"vehicles_count": 11, **OBS_CONFIGS[name]}
    hw = H.make_hw("highway-v0", cfg)
    u = hw.unwrapped
    road = u.road
    lanes = u.config["lanes_count"]
    env, params, _ = from_highway_env(hw)
    rng = np.random.default_rng(60)
    states, want = [], []
    for _ in range(160):
        ego_x = rng.uniform(0, 400)
        for i, v in enumerate(road.vehicles):
            if i == 0:
                x = ego_x
            elif rng.random() < 0.1:  # exact ties in |dx| and the -10 m / 200 m limits
                x = ego_x + rng.choice([5.0, -5.0, -10.0, 10.0, 199.0, -9.0])
            else:
                x = ego_x + rng.uniform(-60, 260)
            y = rng.uniform(-3, 4 * lanes + 1) if rng.random() < 0.3 else 4.0 * rng.integers(lanes)
            h = rng.uniform(-0.3, 0.3) if rng.random() < 0.8 else rng.uniform(-7, 7)
            H.set_vehicle(road, v, (x, y), h, rng.uniform(-5, 40))
        states.append(H.hw_state(hw))
        want.append(u.observation_type.observe())
    got = jax.jit(jax.vmap(env.observe))(H.stack_trees(states))
    want = np.array(want)
    assert got.dtype == jnp.float32 and got.shape == want.shape
    H.assert_close(f"Kinematics obs [{name}]", got, want, atol=1e-6, rtol=0)
    assert (want[:, 1:, 0] == 1).mean() > 0.3  # some vehicles observed


def test_multi_agent_observation():
    cfg = jaxhighway.multi_agent_config(2, 8)
    hw = H.make_hw("highway-v0", cfg)
    u = hw.unwrapped
    env, params, _ = from_highway_env(hw)
    rng = np.random.default_rng(61)
    states, want = [], []
    for _ in range(120):
        _randomize_road(hw, rng, x_span=(0.0, 150.0))
        states.append(H.hw_state(hw))
        want.append(np.stack(u.observation_type.observe()))
    got = jax.jit(jax.vmap(env.observe))(H.stack_trees(states))
    H.assert_close("MultiAgent Kinematics obs", got, np.array(want), atol=1e-6, rtol=0)


# =========================================================================== one frame
FRAME_CONFIGS = {
    # policy_frequency = simulation_frequency: one env step is one integration frame.
    "highway-v0": {"policy_frequency": 15, "vehicles_count": 5, "lanes_count": 3},
    "highway-fast-v0": {"policy_frequency": 5, "vehicles_count": 5, "lanes_count": 3},
}


@pytest.mark.parametrize("env_id", H.slow_except(list(FRAME_CONFIGS), {0}))
def test_one_frame_from_random_states(env_id):
    """One integration frame (meta-action, road.act, kinematics, collisions with impacts
    and crashes) from random, crowded states, through the stable `env.step_env`."""
    hw = H.make_hw(env_id, FRAME_CONFIGS[env_id])
    u = hw.unwrapped
    road = u.road
    env, params, _ = from_highway_env(hw)
    assert env.env_config.n_frames == 1
    rng = np.random.default_rng(70)
    before, after, actions, rewards, obs = [], [], [], [], []
    for _ in range(150):
        _randomize_road(hw, rng, x_span=(100.0, 122.0), y_jitter=1.5, tie_prob=0.0)
        for i, v in enumerate(road.vehicles):
            v.heading = rng.uniform(-0.3, 0.3)
            v.speed = rng.uniform(-3, 35)
            if i == 0:
                v.speed = rng.choice([rng.uniform(15, 35), 22.5, 27.5])
            v.crashed = rng.random() < 0.1
            v.impact = rng.uniform(-0.3, 0.3, 2) if rng.random() < 0.1 else None
            H.set_vehicle(road, v)
        u.time, u.steps = 0.0, 0
        a = int(rng.integers(5))
        before.append(H.hw_state(hw))
        o, r, _, _, _ = hw.step(a)
        after.append(H.hw_state(hw))
        actions.append(a)
        rewards.append(r)
        obs.append(o)
    step = jax.jit(jax.vmap(env.step_env, in_axes=(None, 0, 0, None)))
    g_obs, g_state, g_rew, _, _, _ = step(jax.random.key(0), H.stack_trees(before),
                                          np.array(actions), params)  # fmt: skip
    want = H.stack_trees(after).vehicles
    got = g_state.vehicles
    for field, tol in [("position", 1e-9), ("heading", 1e-9), ("speed", 1e-9), ("impact", 1e-9),
                       ("timer", 1e-12), ("target_speed", 0)]:  # fmt: skip
        H.assert_close(f"{env_id} frame {field}", getattr(got, field), getattr(want, field),
                       atol=tol, rtol=0)  # fmt: skip
    for field in ("lane_index", "target_lane_index", "crashed", "has_impact", "speed_index"):
        H.assert_equal(f"{env_id} frame {field}", getattr(got, field), getattr(want, field))
    H.assert_close(f"{env_id} frame obs", g_obs, np.array(obs), atol=1e-6, rtol=0)
    H.assert_close(f"{env_id} frame reward", g_rew, np.array(rewards), atol=1e-9, rtol=0)
    w = want
    new_crash = np.asarray(w.crashed) & ~np.asarray(H.stack_trees(before).vehicles.crashed)
    assert new_crash.sum() > 20 and np.asarray(w.has_impact).sum() > 20, "too few collisions"
    assert math.isfinite(float(np.max(np.abs(np.asarray(got.position)))))
