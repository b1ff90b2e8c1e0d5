"""Traffic behaviour models (`jaxhighway.behaviors`, `jaxhighway.linear_vehicle`):
highway-env's class constants, the linear controllers against its own methods, one frame
of mixed traffic from random states, seeded resets with randomised behaviours, lock-step
episodes, mixtures in params, and bad input."""

import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway
from jaxhighway import behaviors as B
from parity import from_highway_env
from parity.lockstep import run_episode
from parity.mixed_traffic import mix_traffic
from parity.state_translate import state_from_highway_env

FOUR = {"IDMVehicle": 1, "LinearVehicle": 1, "AggressiveVehicle": 1, "DefensiveVehicle": 1}


def _classes():
    from highway_env import utils

    return [utils.class_from_path(p) for p in B.CLASS_PATHS]


def test_class_constants_are_highway_envs():
    idm, linear, aggressive, defensive = _classes()
    np.testing.assert_array_equal(B.ACCELERATION_RANGE, linear.ACCELERATION_RANGE)
    np.testing.assert_array_equal(B.STEERING_RANGE, linear.STEERING_RANGE)
    assert tuple(linear.STEERING_PARAMETERS) == B.LINEAR_STEERING
    for row, cls in enumerate((linear, aggressive, defensive)):
        assert B.CLASS_ACCELERATION[row] == tuple(cls.ACCELERATION_PARAMETERS), cls
        assert B.CLASS_MIN_ACC_GAIN[row] == cls.LANE_CHANGE_MIN_ACC_GAIN, cls
        assert B.LINEAR_TIME_WANTED == cls.TIME_WANTED, cls
    assert (idm.TIME_WANTED, idm.LANE_CHANGE_MIN_ACC_GAIN) == (1.5, 0.2)


def _random_mixed_state(hw, rng, x_span):
    """Random positions, speeds, targets and classes (random parameters) on the road."""
    u = hw.unwrapped
    road = u.road
    lanes = u.config["lanes_count"]
    mix_traffic(hw, FOUR, int(rng.integers(2**31)))
    for i, v in enumerate(road.vehicles):
        lane = int(rng.integers(lanes))
        y = 4.0 * lane + rng.uniform(-1.5, 1.5)
        H.set_vehicle(road, v, (rng.uniform(*x_span), y), rng.uniform(-0.3, 0.3),
                      rng.uniform(-3, 35))  # fmt: skip
        target = int(np.clip(v.lane_index[2] + rng.choice([-1, 0, 0, 1]), 0, lanes - 1))
        v.target_lane_index = H.lane_id(target)
        if i > 0:
            v.target_speed = rng.uniform(18, 30)
            v.timer = rng.uniform(0, 2)
        v.crashed = rng.random() < 0.05
        v.impact = None


def test_one_frame_of_mixed_traffic_from_random_states():
    """One integration frame of all four classes together (linear acceleration and
    steering, MOBIL predicting with each decider's model and gain, the abort rule with
    each vehicle's time gap), through `env.step_env`, against highway-env's step."""
    cfg = {"policy_frequency": 15, "vehicles_count": 7, "lanes_count": 3,
           "other_vehicles_mixture": FOUR}  # fmt: skip
    with H.x64():
        hw = H.make_hw("highway-v0", cfg)
        env, params, _ = from_highway_env(hw)
        assert env.env_config.n_frames == 1 and env.env_config.mixed_traffic
        rng = np.random.default_rng(3)
        before, after, actions, kinds = [], [], [], []
        for _ in range(150):
            _random_mixed_state(hw, rng, (100.0, 190.0))
            hw.unwrapped.time, hw.unwrapped.steps = 0.0, 0
            a = int(rng.integers(5))
            before.append(state_from_highway_env(hw, mixed=True))
            hw.step(a)
            after.append(H.hw_state(hw))
            actions.append(a)
        step = jax.jit(jax.vmap(env.step_env, in_axes=(None, 0, 0, None)))
        start = H.stack_trees(before)
        _, got, _, _, _, _ = step(jax.random.key(0), start, np.array(actions), params)
        want = H.stack_trees(after).vehicles
        got = got.vehicles
        for field in ("position", "heading", "speed", "timer"):
            H.assert_close(f"mixed frame {field}", getattr(got, field), getattr(want, field),
                           atol=1e-9, rtol=0)  # fmt: skip
        for field in ("lane_index", "target_lane_index", "crashed"):
            H.assert_equal(f"mixed frame {field}", getattr(got, field), getattr(want, field))
        kinds = np.asarray(start.vehicles.behavior.kind)
        changed = np.asarray(want.target_lane_index) != np.asarray(start.vehicles.target_lane_index)
        for k in (B.IDM, B.LINEAR, B.AGGRESSIVE, B.DEFENSIVE):
            assert (changed & (kinds == k)).sum() >= 5, f"too few lane decisions of class {k}"


@pytest.mark.parametrize("vtype", B.CLASS_NAMES[1:])
def test_seeded_reset_replays_randomize_behavior(vtype):
    """`reset_from_highway_seed` draws each vehicle's parameters as highway-env's
    `randomize_behavior` does (3 + 2 uniforms, then DELTA)."""
    with H.x64():
        hw = H.make_hw("highway-v0", {"other_vehicles_type": B.CLASS_PATHS[B.class_id(vtype)]})
        for seed in (0, 7):
            state = H.seeded_reset_against_highway_env(hw, seed, atol=0.0)
            b = state.vehicles.behavior
            traffic = ~np.asarray(state.vehicles.is_controlled)
            assert np.all(np.asarray(b.kind)[traffic] == B.class_id(vtype))
            # Randomised: no two vehicles share their parameters.
            theta = np.asarray(b.acceleration)[traffic]
            assert len({tuple(t) for t in theta}) == traffic.sum()


@pytest.mark.parametrize(
    "env_id, config, seed",
    H.slow_except(
        [
            ("highway-fast-v0", {"other_vehicles_type": B.CLASS_PATHS[B.LINEAR]}, 0),
            ("highway-fast-v0", {"other_vehicles_type": B.CLASS_PATHS[B.AGGRESSIVE]}, 1),
            ("highway-v0", {"other_vehicles_mixture": FOUR, "duration": 15}, 2),
        ],
        {0},
    ),
)
def test_lockstep_episodes(env_id, config, seed):
    """Whole episodes with traffic against highway-env, float64 default mode: within
    1e-6 m with the same discrete events (bit-exact mode: `python -m parity`)."""
    with H.x64():
        r = run_episode(env_id, config, seed, "random")
    assert r.first_divergence is None, r.mismatches
    assert r.first_over_tolerance is None, r.mismatches
    assert r.max_errors["position"] < 1e-6


# (env id, road of the two parallel lanes used) for a kinematic ego among linear traffic.
KINEMATIC_EGO_ROADS = {"highway-v0": ("0", "1"), "merge-v0": ("a", "b")}


@pytest.mark.parametrize("env_id", H.slow_except(list(KINEMATIC_EGO_ROADS), {1}))
def test_linear_traffic_predicts_a_kinematic_ego_at_its_own_speed(env_id):
    """A LinearVehicle predicts a vehicle's acceleration from `getattr(ego, "target_speed",
    ego.speed)`: a kinematic controlled Vehicle (ContinuousAction) has no target speed,
    so MOBIL predicts it holds its speed (vt = 0) when the linear vehicle moves in front
    of it. Here that change is safe in highway-env (it happens), and reading the
    ego's target as 0 (vt = -v, as the IDM's default reads it) would forbid it."""
    f, t = KINEMATIC_EGO_ROADS[env_id]
    # merge-v0's reward tests `action in [0, 2]`: highway-env needs a 1-axis action there.
    cfg = {"other_vehicles_type": B.CLASS_PATHS[B.LINEAR], "policy_frequency": 15,
           "action": {"type": "ContinuousAction", "lateral": env_id == "highway-v0"}}  # fmt: skip
    if env_id == "highway-v0":
        cfg.update(vehicles_count=2, lanes_count=2)
    action = np.zeros(2 if env_id == "highway-v0" else 1)
    with H.x64():
        hw = H.make_hw(env_id, cfg)
        road = hw.unwrapped.road
        ego, linear, slow, *rest = road.vehicles
        spots = [(ego, 40.0, 1, 22.0), (linear, 125.0, 0, 20.0), (slow, 140.0, 0, 15.0)]
        spots += [(v, 10.0 - 15 * i, 0, 15.0) for i, v in enumerate(rest[:-1])]
        if env_id == "highway-v0":
            spots += [(rest[-1], -20.0, 0, 15.0)] if rest else []
        for v, x, lane, speed in spots:
            H.set_vehicle(road, v, (x, 4.0 * lane), 0.0, speed, timer=0.2)
            if v is not ego:
                v.target_lane_index, v.target_speed = (f, t, lane), speed
        linear.target_speed, linear.timer = 30.0, 1.5
        env, params, state = from_highway_env(hw)
        hw.step(action)
        assert linear.target_lane_index == (f, t, 1)  # highway-env moves in front of the ego
        _, got, *_ = env.step_env(jax.random.key(0), state, action, params)
        want = H.hw_state(hw).vehicles
        H.assert_equal("target lanes", got.vehicles.target_lane_index, want.target_lane_index)
        H.assert_close("positions", got.vehicles.position, want.position, atol=1e-9, rtol=0)


def test_linear_traffic_predicts_an_obstacle_behind_it():
    """A LinearVehicle's MOBIL predicts the acceleration of whatever is behind it on the
    candidate lane, a static obstacle too (speed 0, no target, its distance on the lane it
    was created on): 5 m ahead of an obstacle the move is unsafe (dp = -5 m), 15 m ahead
    it is made; the IDM would predict 0 for an obstacle and move in both. (merge-v0's
    ramp lane is `forbidden`, so its own traffic never tries it: opened here, in both
    simulators, as `params.lanes.forbidden` lets a user.)"""
    from highway_env.vehicle.objects import Obstacle

    decisions = []
    with H.x64():
        for obstacle_x in (290.0, 280.0):
            hw = H.make_hw("merge-v0", {"other_vehicles_type": B.CLASS_PATHS[B.LINEAR],
                                        "policy_frequency": 15})  # fmt: skip
            road = hw.unwrapped.road
            road.objects[0] = Obstacle(road, np.array([obstacle_x, 8.0]))
            ego, linear, slow, *rest = road.vehicles
            # Slow vehicles ahead on the linear vehicle's lane and on the left one.
            spots = [(ego, 40.0, 4.0, 22.0), (linear, 295.0, 4.0, 20.0), (slow, 305.0, 4.0, 5.0),
                     (rest[0], 300.0, 0.0, 5.0), (rest[1], 10.0, 4.0, 15.0)]  # fmt: skip
            for v, x, y, speed in spots:
                H.set_vehicle(road, v, (x, y), 0.0, speed, timer=0.2)
                v.target_lane_index, v.target_speed = v.lane_index, speed
            linear.target_speed, linear.timer = 30.0, 1.5
            road.network.get_lane(("b", "c", 2)).forbidden = False
            env, params, state = from_highway_env(hw)
            forbidden = params.lanes.forbidden.at[env.spec.lane_id(("b", "c", 2))].set(False)
            params = params.replace(lanes=params.lanes.replace(forbidden=forbidden))
            hw.step(1)
            decisions.append(linear.target_lane_index)
            _, got, *_ = env.step_env(jax.random.key(0), state, 1, params)
            want = H.hw_state(hw).vehicles
            H.assert_equal("target lanes", got.vehicles.target_lane_index, want.target_lane_index)
    assert decisions == [("b", "c", 1), ("b", "c", 2)], decisions


NETWORK_CASES = [
    ("roundabout-v0", {"other_vehicles_type": B.CLASS_PATHS[B.LINEAR]}, 0),
    ("merge-v0", {"other_vehicles_mixture": FOUR}, 0),
    ("exit-v0", {"other_vehicles_type": B.CLASS_PATHS[B.LINEAR]}, 1),
    ("two-way-v0", {"other_vehicles_mixture": FOUR}, 2),
    ("u-turn-v0", {"other_vehicles_type": B.CLASS_PATHS[B.AGGRESSIVE]}, 3),
    ("merge-generic-v0", {"other_vehicles_type": B.CLASS_PATHS[B.DEFENSIVE]}, 4),
    ("roundabout-generic-v1", {"other_vehicles_mixture": FOUR}, 5),
]


@pytest.mark.parametrize("env_id, config, seed", H.slow_except(NETWORK_CASES, {0}))
def test_network_lockstep_episodes(env_id, config, seed):
    """Every traffic class on the road networks (curved and sine lanes, routes, merge-v0's
    obstacle), whole episodes against highway-env (merge-v0: 60 steps), float64 default
    mode: within 1e-6 m with the same discrete events (bit-exact: `python -m parity`)."""
    with H.x64():
        r = run_episode(env_id, config, seed, "random", max_steps=60)
    assert r.first_divergence is None, r.mismatches
    assert r.first_over_tolerance is None, r.mismatches


@pytest.mark.parametrize(
    "env_id, config",
    H.slow_except(
        [
            ("roundabout-v0", {}),  # every traffic vehicle randomised
            ("u-turn-v0", {}),  # the first one only
            ("merge-generic-v1", {}),  # none (class constants)
            (
                "roundabout-generic-v0",
                {"roundabout_lanes": 1, "vehicles_count": 25},
            ),  # absent slots
        ],
        {0},
    ),
)
def test_network_seeded_reset_replays_randomize_behavior(env_id, config):
    """`reset_from_highway_seed` on the networks draws a LinearVehicle's parameters where
    highway-env's scenario calls `randomize_behavior` (3 + 2 uniforms before DELTA), and
    keeps the class constants elsewhere (within 1e-12: the roundabouts' default-mode
    trigonometry; bit-exact mode: `python -m parity.reset_equality`)."""
    config = {**config, "other_vehicles_type": B.CLASS_PATHS[B.DEFENSIVE]}
    with H.x64():
        hw = H.make_hw(env_id, config)
        state = H.seeded_reset_against_highway_env(hw, 3)
    b = state.vehicles.behavior
    traffic = ~np.asarray(state.vehicles.is_controlled) & np.asarray(
        True if state.vehicles.present is None else state.vehicles.present
    )
    assert np.all(np.asarray(b.kind)[traffic] == B.DEFENSIVE)
    constant = np.all(np.asarray(b.acceleration) == B.CLASS_ACCELERATION[B.DEFENSIVE - 1], axis=1)
    assert np.any(~constant[traffic]) == (env_id != "merge-generic-v1")
    assert np.any(constant[traffic]) == (env_id in ("u-turn-v0", "merge-generic-v1"))


def test_network_spawn_randomizes_as_the_scenario_does():
    """The sampled reset draws linear parameters for the vehicles highway-env randomises
    (u-turn-v0: the first traffic vehicle only) unless `randomize_behavior` says
    otherwise; the seeded reset refuses a choice highway-env's scenario does not make."""
    for choice, drawn in ((None, [True] + [False] * 5), (True, [True] * 6), (False, [False] * 6)):
        env, params = jaxhighway.make("u-turn-v0", {"other_vehicles_type": "AggressiveVehicle",
                                                    "randomize_behavior": choice})  # fmt: skip
        _, state = env.reset(jax.random.key(0), params)
        theta = np.asarray(state.vehicles.behavior.acceleration)[env.num_agents :]
        constant = np.all(np.isclose(theta, B.CLASS_ACCELERATION[B.AGGRESSIVE - 1]), axis=1)
        np.testing.assert_array_equal(~constant, drawn)
        if choice is not None:
            with pytest.raises(ValueError, match="randomize_behavior"):
                jaxhighway.reset_from_highway_seed(env, params, 0)
    # highway-env's own choices there: every vehicle on the roundabout, none on merge-v0.
    for env_id, choice in (("roundabout-v0", True), ("merge-v0", False)):
        env, params = jaxhighway.make(env_id, {"other_vehicles_type": "LinearVehicle",
                                               "randomize_behavior": choice})  # fmt: skip
        jaxhighway.reset_from_highway_seed(env, params, 0)
        with pytest.raises(ValueError, match="randomize_behavior"):
            env, params = jaxhighway.make(env_id, {"other_vehicles_type": "LinearVehicle",
                                                   "randomize_behavior": not choice})  # fmt: skip
            jaxhighway.reset_from_highway_seed(env, params, 0)


def test_mixture_is_a_param():
    """The class fractions are params: changing them does not retrace, and each class
    comes out at its fraction."""
    env, params = jaxhighway.make("highway-fast-v0", {"other_vehicles_mixture": {"IDMVehicle": 1}})
    traces = []

    def kinds(key, mixture):
        traces.append(None)
        p = params.replace(behavior=params.behavior.replace(mixture=mixture))
        _, state = env.reset_env(key, p)
        return state.vehicles.behavior.kind

    batched = jax.jit(jax.vmap(kinds, in_axes=(0, None)))
    keys = jax.random.split(jax.random.key(0), 400)
    all_idm = np.asarray(batched(keys, jnp.array([1.0, 0, 0, 0])))
    mixed = np.asarray(batched(keys, jnp.array([0.1, 0.2, 0.3, 0.4])))
    assert len(traces) == 1
    assert np.all(all_idm == B.IDM)
    traffic = mixed[:, 1:].ravel()  # slot 0 is the controlled vehicle
    fractions = np.bincount(traffic, minlength=4) / traffic.size
    np.testing.assert_allclose(fractions, [0.1, 0.2, 0.3, 0.4], atol=0.02)
    assert np.all(mixed[:, 0] == B.IDM)


def test_class_parameters_without_randomization():
    """randomize_behavior=False keeps each class's own vectors: Aggressive and Defensive
    drivers then differ (with highway-env's randomisation they share one range)."""
    env, params = jaxhighway.make("highway-v0", {"other_vehicles_mixture": FOUR,
                                                 "randomize_behavior": False})  # fmt: skip
    assert not bool(params.behavior.randomize)
    _, state = env.reset(jax.random.key(0), params)
    state.vehicles.validate()
    b = state.vehicles.behavior
    kind, theta = np.asarray(b.kind), np.asarray(b.acceleration)
    for k in (B.LINEAR, B.AGGRESSIVE, B.DEFENSIVE):
        rows = theta[kind == k]
        assert len(rows) > 0
        np.testing.assert_allclose(rows, np.broadcast_to(B.CLASS_ACCELERATION[k - 1], rows.shape),
                                   rtol=1e-6)  # fmt: skip
    np.testing.assert_array_equal(np.asarray(b.time_wanted)[kind == B.IDM], 1.5)
    env, params = jaxhighway.make("highway-v0", {"other_vehicles_type": "LinearVehicle",
                                                 "randomize_behavior": False})  # fmt: skip
    with pytest.raises(ValueError, match="randomize_behavior"):
        jaxhighway.reset_from_highway_seed(env, params, 0)
    with pytest.raises(ValueError, match="randomize_behavior"):
        jaxhighway.make("highway-v0", {"randomize_behavior": "yes"})


def test_linear_traffic_float32_rollout_is_finite():
    env, params = jaxhighway.make("highway-fast-v0", {"other_vehicles_type": "DefensiveVehicle"})
    obs, state = env.reset(jax.random.key(1), params)
    for t in range(10):
        obs, state, reward, *_ = env.step(jax.random.key(t), state, 3, params)
    assert np.isfinite(np.asarray(state.vehicles.position)).all()
    assert np.isfinite(np.asarray(obs)).all()


@pytest.mark.parametrize(
    "config, match",
    [
        ({"other_vehicles_type": "highway_env.vehicle.behavior.FooVehicle"}, "other_vehicles_type"),
        ({"other_vehicles_type": 3}, "other_vehicles_type"),
        ({"other_vehicles_mixture": {"Linear": 1}}, "unknown class"),
        ({"other_vehicles_mixture": {"LinearVehicle": -1}}, "weight"),
        ({"other_vehicles_mixture": {"LinearVehicle": 0}}, "positive sum"),
        ({"other_vehicles_mixture": [0.5, 0.5]}, "other_vehicles_mixture"),
    ],
)
def test_bad_traffic_config(config, match):
    with pytest.raises(ValueError, match=match):
        jaxhighway.make("highway-v0", config)


def test_bad_traffic_params():
    env, params = jaxhighway.make("highway-v0", {"other_vehicles_mixture": FOUR})
    with pytest.raises(ValueError, match="mixture"):
        params.behavior.replace(mixture=[1.0, -1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="other_vehicles_mixture"):
        jaxhighway.reset_from_highway_seed(env, params, 0)
