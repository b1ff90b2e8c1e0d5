"""ContinuousAction and DiscreteAction on the highway: the command map against
highway-env's own action types, lock-step parity (x64), the way users call the env, and
bad inputs."""

import gymnasium as gym
import highway_env  # noqa: F401
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import QUICK_STEPS, slow_except

import jaxhighway
import jaxhighway.adapters  # noqa: F401  (registers the Gymnasium ids)
from jaxhighway.continuous_actions import commands, discrete_action_table
from parity.lockstep import run_episode

CONTINUOUS = {"action": {"type": "ContinuousAction"}}
DISCRETE_5 = {"action": {"type": "DiscreteAction", "actions_per_axis": 5}}
MULTI_CONTINUOUS = {
    **jaxhighway.multi_agent_config(3, 10),
    "action": {"type": "MultiAgentAction", "action_config": {"type": "ContinuousAction"}},
}


def stored_action(hw, action):
    """highway-env's (acceleration, steering) after `act`, as Vehicle.clip_actions
    converts them (`float`)."""
    u = hw.unwrapped
    u.action_type.act(action)
    a = u.vehicle.action
    return float(a["acceleration"]), float(a["steering"])


@pytest.mark.parametrize("per_axis", [2, 3, 5, 7])
def test_discrete_action_table_is_highway_envs(per_axis):
    cfg = {"action": {"type": "DiscreteAction", "actions_per_axis": per_axis}}
    hw = gym.make("highway-v0", config=cfg)
    hw.reset(seed=0)
    env, _ = jaxhighway.make("highway-v0", config=cfg)
    table = discrete_action_table(env.env_config)
    assert env.num_actions == per_axis**2 == len(table)
    for i in range(env.num_actions):
        assert stored_action(hw, i) == tuple(table[i])  # bit for bit


@pytest.mark.usefixtures("x64")
@pytest.mark.parametrize(
    "options",
    [{}, {"lateral": False}, {"longitudinal": False},
     {"acceleration_range": [-3, 2], "steering_range": [-0.2, 0.4], "clip": False}],
)  # fmt: skip
def test_continuous_commands_are_highway_envs(options):
    cfg = {"action": {"type": "ContinuousAction", **options}}
    hw = gym.make("highway-v0", config=cfg)
    hw.reset(seed=0)
    env, _ = jaxhighway.make("highway-v0", config=cfg)
    size = env.action_shape[0]
    rng = np.random.default_rng(0)
    for action in rng.uniform(-1.3, 1.3, (20, size)):
        # exact: the map as NumPy rounds it (bit-exact mode's path)
        acc, steering = commands(jnp.asarray(action), env.env_config, 1, jnp.float64, True)
        assert (float(acc[0]), float(steering[0])) == stored_action(hw, action)


LOCKSTEP = [
    (CONTINUOUS, "random"),
    (CONTINUOUS, "gentle"),
    (DISCRETE_5, "random"),
    (MULTI_CONTINUOUS, "gentle"),
    # the speed cap is reached and held by the stored, clipped command
    ({"action": {"type": "ContinuousAction", "speed_range": [15, 28], "lateral": False}},
     "random"),
]  # fmt: skip


def _lockstep(config, policy, seed, max_steps=None):
    r = run_episode("highway-v0", config, seed, policy, max_steps=max_steps)
    assert r.first_divergence is None, (seed, r.mismatches)
    assert r.first_over_tolerance is None, (seed, r.mismatches)


@pytest.mark.usefixtures("x64")
@pytest.mark.parity
@pytest.mark.parametrize(("config", "policy"), slow_except(LOCKSTEP, {2}))
def test_lockstep_parity_with_highway_env(config, policy):
    # whole episodes: the -m slow test below and python -m parity
    _lockstep(config, policy, 0, max_steps=QUICK_STEPS)


@pytest.mark.usefixtures("x64")
@pytest.mark.parity
@pytest.mark.slow
@pytest.mark.parametrize(("config", "policy"), LOCKSTEP)
def test_lockstep_parity_with_highway_env_more_seeds(config, policy):
    # seed 1 of the multi-agent config is a default-mode knife-edge (DIVERGENCES item 22)
    seeds = (2, 3) if config is MULTI_CONTINUOUS else (1, 2)
    for seed in seeds:
        _lockstep(config, policy, seed)


def test_speed_range_caps_the_speed():
    cfg = {"action": {"type": "ContinuousAction", "speed_range": [10, 27], "lateral": False}}
    env, params = jaxhighway.make("highway-v0", config=cfg)
    obs, state = env.reset(jax.random.key(0), params)
    for t in range(8):
        obs, state, *_, info = env.step(jax.random.key(t), state, jnp.ones(1), params)
    # full throttle: held just above the cap (the clip acts once the cap is passed)
    assert 27.0 <= float(info["speed"]) < 27.0 + 5.0 / 15 + 1e-5


def test_continuous_env_inside_users_jit_vmap_scan():
    env, params = jaxhighway.make("highway-v0", config=MULTI_CONTINUOUS)
    assert env.action_shape == (3, 2)

    @jax.jit
    def rollout(key):
        keys = jax.random.split(key, 8)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

        def step(state, key):
            a = jax.random.uniform(key, (8, 3, 2), minval=-0.2, maxval=0.2)
            obs, state, reward, *_ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                jax.random.split(key, 8), state, a, params
            )
            return state, (obs, reward)

        return jax.lax.scan(step, state, jax.random.split(key, 10))[1]

    obs, reward = rollout(jax.random.key(0))
    assert obs.shape == (10, 8, 3, 5, 5) and reward.shape == (10, 8, 3)
    assert np.isfinite(np.asarray(obs)).all() and np.isfinite(np.asarray(reward)).all()


def test_checked_env_refuses_bad_continuous_actions():
    env, params = jaxhighway.make("highway-v0", config=CONTINUOUS, checked=True)
    _, state = env.reset(jax.random.key(0), params)
    with pytest.raises(ValueError, match="must be finite"):
        env.step(jax.random.key(0), state, jnp.array([0.0, jnp.nan]), params)
    with pytest.raises(ValueError, match=r"of shape \(2,\)"):
        env.step(jax.random.key(0), state, jnp.zeros(3), params)
    with pytest.raises(ValueError, match="no discrete actions"):
        _ = env.num_actions


def test_unchecked_env_treats_non_finite_actions_as_zero():
    env, params = jaxhighway.make("highway-v0", config=CONTINUOUS)
    _, state = env.reset(jax.random.key(0), params)
    a = env.step(jax.random.key(0), state, jnp.array([jnp.nan, jnp.inf]), params)
    b = env.step(jax.random.key(0), state, jnp.zeros(2), params)
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))


@pytest.mark.parametrize(
    ("env_id", "action", "error", "match"),
    [
        ("highway-v0", {"type": "ContinuousAction", "lateral": False, "longitudinal": False},
         ValueError, "longitudinal and/or lateral"),
        ("highway-v0", {"type": "ContinuousAction", "acceleration_range": [2, 2]}, ValueError,
         "acceleration_range"),
        ("highway-v0", {"type": "ContinuousAction", "speed_range": [30, 10]}, ValueError,
         "speed_range"),
        ("highway-v0", {"type": "DiscreteAction", "actions_per_axis": 0}, ValueError,
         "actions_per_axis"),
        ("highway-v0", {"type": "ContinuousAction", "actions_per_axis": 3}, ValueError,
         "unknown action key"),
        ("two-way-v0", {"type": "ContinuousAction"}, ValueError, "speed_index"),
        ("two-way-v0", {"type": "DiscreteAction"}, ValueError, "speed_index"),
    ],
)  # fmt: skip
def test_bad_action_configs(env_id, action, error, match):
    with pytest.raises(error, match=match):
        jaxhighway.make(env_id, config={"action": action})


# Kinematic controlled vehicles on road networks (merge-v0's and roundabout-v0's rewards
# take a 1-axis ContinuousAction in highway-env; u-turn-v0's TimeToCollision needs MDP
# vehicles). The other parity suites: python -m parity --suite merge-discrete-action ...
NETWORK_LOCKSTEP = slow_except([
    ("exit-v0", {"action": {"type": "ContinuousAction"}}),
    ("merge-v0", {"action": {"type": "ContinuousAction", "lateral": False}}),
    ("roundabout-v0", DISCRETE_5),
    ("u-turn-v0", {"observation": {"type": "Kinematics"}, **DISCRETE_5}),
    ("exit-v0", {**jaxhighway.multi_agent_config(2, None, "exit-v0"),
                 "action": {"type": "MultiAgentAction",
                            "action_config": {"type": "ContinuousAction"}}}),
], {0})  # fmt: skip


@pytest.mark.usefixtures("x64")
@pytest.mark.parity
@pytest.mark.parametrize(("env_id", "config"), NETWORK_LOCKSTEP)
def test_lockstep_parity_on_road_networks(env_id, config):
    r = run_episode(env_id, config, 0, "random", until_truncated=True, max_steps=30)
    assert r.steps > 5
    assert r.first_divergence is None, r.mismatches
    assert r.first_over_tolerance is None, r.mismatches


def test_kinematic_ego_on_a_road_network_has_no_route_or_target():
    env, params = jaxhighway.make("roundabout-v0", CONTINUOUS)
    obs, state = env.reset(jax.random.key(0), params)
    v = state.vehicles
    assert int(v.target_lane_index[0]) == -1 and float(v.target_speed[0]) == 0
    assert not bool(v.route.at_head()[2][0]) and bool(v.route.at_head()[2][1])
    _, state, reward, *_ = env.step(jax.random.key(1), state, jnp.asarray([1.0, 0.0]), params)
    # Full throttle on the ego only: its speed rose, its target is still none.
    assert float(state.vehicles.speed[0]) > float(v.speed[0])
    assert int(state.vehicles.target_lane_index[0]) == -1 and np.isfinite(float(reward))


# dynamical=True: BicycleVehicles (tyre friction, RK4); the crash of exit-v0 seed 1 at
# step 0 keeps a pending impact that BicycleVehicle.step never applies.
DYNAMICAL = {"action": {"type": "ContinuousAction", "dynamical": True}}
DYNAMICAL_LOCKSTEP = [
    ("highway-v0", DYNAMICAL, 0),
    ("exit-v0", DYNAMICAL, 1),
    ("highway-v0", {**MULTI_CONTINUOUS, "action": {"type": "MultiAgentAction", "action_config":
                    DYNAMICAL["action"]}}, 2),
]  # fmt: skip


def _bicycle_lockstep(env_id, config, seed, max_steps):
    r = run_episode(env_id, config, seed, "random", until_truncated=True, max_steps=max_steps)
    assert r.steps >= min(max_steps or 18, 18) and r.first_divergence is None, r.mismatches
    assert r.first_over_tolerance is None, r.mismatches


@pytest.mark.usefixtures("x64")
@pytest.mark.parity
@pytest.mark.parametrize(("env_id", "config", "seed"), DYNAMICAL_LOCKSTEP[:1])
def test_bicycle_vehicle_lockstep_parity(env_id, config, seed):
    _bicycle_lockstep(env_id, config, seed, QUICK_STEPS)


@pytest.mark.usefixtures("x64")
@pytest.mark.parity
@pytest.mark.slow
@pytest.mark.parametrize(("env_id", "config", "seed"), DYNAMICAL_LOCKSTEP)
def test_bicycle_vehicle_lockstep_parity_whole_episodes(env_id, config, seed):
    _bicycle_lockstep(env_id, config, seed, None)


def test_bicycle_derivative_and_rk4_are_highway_envs(x64):
    """`bicycle.rk4` on random states (low-speed branch, wide slip) against
    BicycleVehicle.derivative_func and dynamics.rk4 themselves."""
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.dynamics import BicycleVehicle, rk4

    from jaxhighway import bicycle

    rng = np.random.default_rng(0)
    road = Road(RoadNetwork.straight_road_network(1))
    for _ in range(40):
        speed, lateral, yaw = rng.uniform(-3, 30), rng.uniform(-3, 3), rng.uniform(-6, 6)
        heading, steering, acc = rng.uniform(-4, 4), rng.uniform(-1.5, 1.5), rng.uniform(-5, 5)
        v = BicycleVehicle(road, [rng.uniform(0, 100), rng.uniform(-4, 8)], heading, speed)
        v.lateral_speed, v.yaw_rate = lateral, yaw
        v.action = {"steering": steering, "acceleration": acc}
        want = rk4(v.derivative_func, v.state, dt=1 / 15)[:, 0]
        state = tuple(jnp.asarray(x) for x in v.state[:, 0])
        got = bicycle.rk4(state, jnp.asarray(steering), jnp.asarray(acc), 1 / 15)
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-12)
        exact = bicycle._rk4_numpy(1 / 15, *v.state[:, 0], steering, acc)
        np.testing.assert_array_equal(exact, want)


def test_time_to_collision_needs_mdp_vehicles():
    cfg = {**CONTINUOUS, "observation": {"type": "TimeToCollision"}}
    with pytest.raises(ValueError, match="needs MDP vehicles"):
        jaxhighway.make("highway-v0", config=cfg)


def test_gymnasium_adapters_take_continuous_actions():
    env = gym.make("jaxhighway/highway-v0", config=CONTINUOUS)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    env.reset(seed=0)
    obs, reward, *_ = env.step(env.action_space.sample())
    assert obs.shape == (5, 5) and np.isfinite(reward)
    with pytest.raises(ValueError, match="must be finite"):
        env.step(np.array([np.nan, 0.0]))
    envs = gym.make_vec("jaxhighway/highway-fast-v0", num_envs=3, config=CONTINUOUS)
    assert envs.action_space.shape == (3, 2)
    envs.reset(seed=0)
    obs, reward, *_ = envs.step(envs.action_space.sample())
    assert obs.shape == (3, 5, 5) and reward.shape == (3,)


def test_gymnax_space_and_discrete_only_adapters():
    from jaxhighway.adapters.gymnax import GymnaxHighway
    from jaxhighway.adapters.pettingzoo_env import JaxHighwayParallelEnv

    space = GymnaxHighway("highway-v0", config=MULTI_CONTINUOUS).action_space()
    assert space.shape == (3, 2) and float(np.min(space.low)) == -1.0
    with pytest.raises(NotImplementedError, match="ContinuousAction"):
        JaxHighwayParallelEnv("highway-v0", config=CONTINUOUS)
    # DiscreteAction is a discrete space: every adapter takes it
    assert JaxHighwayParallelEnv("highway-v0", config=DISCRETE_5).action_space("agent_0").n == 25


def test_dqn_trains_on_discrete_actions():
    from algos import dqn, evaluation

    config = dqn.Config(action="DiscreteAction", actions_per_axis=3, num_envs=2,
                        total_timesteps=48, buffer_size=64, learning_starts=16, batch_size=8,
                        hidden_sizes=(8,), vehicles_count=3, duration=4)  # fmt: skip
    env, _ = dqn.make_env(config)
    assert env.num_actions == 9
    assert evaluation.idle_action(env.env_config) == 4  # (0 m/s2, 0 rad)
    out = jax.jit(dqn.make_train(config))(jax.random.key(0))
    loss = np.asarray(out["metrics"]["loss"])
    assert np.isfinite(loss[~np.isnan(loss)]).all() and (~np.isnan(loss)).any()
