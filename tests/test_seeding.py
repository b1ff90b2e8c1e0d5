"""`jaxhighway.reset_from_highway_seed` against highway-env's own `reset(seed=...)`.

With jax_enable_x64 on, the replayed state must equal `parity.from_highway_env(hw)` bit for
bit (every field, dtype included) and the observation must equal highway-env's. In float32
every float field must be the float32 rounding of highway-env's value.
"""

import ast
import os
import sys

import gymnasium as gym
import helpers as H
import highway_env  # noqa: F401  (registers the ids)
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway
from parity import from_highway_env

MULTI_AGENT = jaxhighway.multi_agent_config(3, 10)
CONFIGS = {
    "highway-v0": ("highway-v0", {}),
    "highway-fast-v0": ("highway-fast-v0", {}),
    "multi-agent": ("highway-v0", MULTI_AGENT),
    # 3 lanes: Lemire threshold (2^32 - 3) mod 3 = 1, fixed ego lane (no ego lane draw).
    "lanes3-density1.5-lane1": (
        "highway-v0",
        {"lanes_count": 3, "vehicles_density": 1.5, "initial_lane_id": 1},
    ),
    # Non-dyadic spacing, two interleaved controlled vehicles.
    "lanes5-spacing1.2-2ego": (
        "highway-v0",
        {"lanes_count": 5, "ego_spacing": 1.2, "controlled_vehicles": 2},
    ),
    # One lane: the lane draw consumes nothing. fast-v0 traffic, uneven bins (4, 3, 3);
    # same vehicle count as "multi-agent", so the eager observation ops are shared.
    "fast-1lane-3ego": (
        "highway-fast-v0",
        {"lanes_count": 1, "vehicles_count": 10, "controlled_vehicles": 3},
    ),
    # Kinematic controlled vehicles: no target lane, target speed or speed index.
    "continuous": ("highway-v0", {"action": {"type": "ContinuousAction"}}),
    "discrete-action-multi-agent": (
        "highway-v0",
        {
            **H.MULTI_AGENT,
            "action": {"type": "MultiAgentAction", "action_config": {"type": "DiscreteAction"}},
        },
    ),  # fmt: skip
}
SEEDS = [*range(14), 123, 2024, 99_999, 2**31 - 1, 2**32 + 7, 2**64 + 12345]
SWEEP_SEEDS = range(1000, 1200)


def _hw(env_id: str, config: dict):
    return gym.make(env_id, config=dict(config))


def _assert_state_equal(label: str, got, want) -> None:
    """Every leaf of two EnvStates bit-equal, with equal dtypes and shapes."""
    for part in ("time", "steps"):
        a, b = np.asarray(getattr(got, part)), np.asarray(getattr(want, part))
        assert a.dtype == b.dtype, f"{label}: {part} dtype {a.dtype} vs {b.dtype}"
        H.assert_equal(f"{label}: {part}", a, b)
    for field in got.vehicles.__dataclass_fields__:
        a = np.asarray(getattr(got.vehicles, field))
        b = np.asarray(getattr(want.vehicles, field))
        assert a.dtype == b.dtype, f"{label}: {field} dtype {a.dtype} (jaxhighway) vs {b.dtype}"
        H.assert_equal(f"{label}: {field}", a, b)


def _check_config(name: str, seeds) -> None:
    env_id, config = CONFIGS[name]
    with H.x64():
        env, params = jaxhighway.make(env_id, config)
        hw = _hw(env_id, config)
        hw.reset(seed=0)
        # The env and params that mirror highway-env's are the ones made here.
        mirror_env, mirror_params, _ = from_highway_env(hw)
        assert mirror_env.env_config == env.env_config
        for a, b in zip(jax.tree.leaves(mirror_params), jax.tree.leaves(params), strict=True):
            H.assert_equal(f"{name}: params", a, b)
        for seed in seeds:
            hw_obs, _ = hw.reset(seed=seed)
            want = H.hw_state(hw)  # = from_highway_env(hw)[2], without re-making the env
            obs, state = jaxhighway.reset_from_highway_seed(env, params, seed)
            label = f"{name} seed={seed}"
            assert want.vehicles.position.dtype == jnp.float64
            _assert_state_equal(label, state, want)
            obs, hw_obs = np.asarray(obs), np.asarray(hw_obs)
            assert obs.dtype == hw_obs.dtype, f"{label}: obs dtype {obs.dtype} vs {hw_obs.dtype}"
            H.assert_equal(f"{label}: obs", obs, hw_obs)
        hw.close()


@pytest.mark.parametrize("name", list(CONFIGS))
def test_matches_highway_env_reset(name):
    _check_config(name, SEEDS)


@pytest.mark.slow
@pytest.mark.parity
@pytest.mark.parametrize("name", list(CONFIGS))
def test_matches_highway_env_reset_sweep(name):
    _check_config(name, SWEEP_SEEDS)


def test_changed_params_are_used(x64):
    """Params changed after `make` (not the env's config) drive the replay."""
    env, params = jaxhighway.make("highway-v0")
    params = params.replace(
        ego_spacing=jnp.asarray(1.2, jnp.float64),
        vehicles_density=jnp.asarray(1.5, jnp.float64),
        initial_lane_id=jnp.asarray(2, jnp.int32),
    )
    hw = _hw("highway-v0", {"ego_spacing": 1.2, "vehicles_density": 1.5, "initial_lane_id": 2})
    for seed in range(5):
        hw_obs, _ = hw.reset(seed=seed)
        _, _, want = from_highway_env(hw)
        obs, state = jaxhighway.reset_from_highway_seed(env, params, seed)
        _assert_state_equal(f"seed={seed}", state, want)
        H.assert_equal(f"seed={seed}: obs", np.asarray(obs), hw_obs)


def test_lane_change_delay_sets_the_reset_timer(x64, monkeypatch):
    """IDMVehicle's initial timer is (x + y) pi mod LANE_CHANGE_DELAY: with the class
    constant changed in highway-env and `params.mobil.lane_change_delay` in jaxhighway,
    both reset paths agree with highway-env (the timer once used a fixed modulus of 1)."""
    from highway_env.vehicle.behavior import IDMVehicle

    monkeypatch.setattr(IDMVehicle, "LANE_CHANGE_DELAY", 0.5)
    env, params = jaxhighway.make("highway-v0")
    params = params.replace(mobil=params.mobil.replace(lane_change_delay=0.5))
    hw = _hw("highway-v0", {})
    for seed in range(3):
        hw.reset(seed=seed)
        want = np.array([v.timer for v in hw.unwrapped.road.vehicles[1:]])
        assert want.max() < 0.5
        _, state = jaxhighway.reset_from_highway_seed(env, params, seed)
        H.assert_equal(f"seed={seed}: timer", np.asarray(state.vehicles.timer)[1:], want)
    _, state = env.reset(jax.random.key(0), params)
    timers = np.asarray(state.vehicles.timer)[1:]
    assert (timers < 0.5).all() and timers.max() > 0.25


FLOAT32_CONFIG = "lanes5-spacing1.2-2ego"


def test_float32():
    """Default precision: float fields are the float32 rounding of highway-env's float64
    values (ego_spacing 1.2, not a float32 number, included), and the observation is
    within float32 rounding."""
    name = FLOAT32_CONFIG
    env_id, config = CONFIGS[name]
    with H.precision("float32"):
        env, params = jaxhighway.make(env_id, config)
        hw = _hw(env_id, config)
        for seed in range(5):
            hw_obs = np.asarray(hw.reset(seed=seed)[0])
            with H.x64():
                want = H.hw_state(hw)
            obs, state = jaxhighway.reset_from_highway_seed(env, params, seed)
            label = f"{name} seed={seed} (float32)"
            v, w = state.vehicles, want.vehicles
            for field in v.__dataclass_fields__:
                a, b = np.asarray(getattr(v, field)), np.asarray(getattr(w, field))
                if b.dtype == np.float64:
                    assert a.dtype == np.float32, f"{label}: {field} dtype {a.dtype}"
                    b = b.astype(np.float32)
                H.assert_equal(f"{label}: {field}", a, b)
            assert np.asarray(state.time).dtype == np.float32
            assert obs.dtype == jnp.float32 and obs.shape == hw_obs.shape
            H.assert_close(f"{label}: obs", obs, hw_obs, atol=1e-5, rtol=1e-5)


def test_seed_validation():
    env, params = jaxhighway.make(*CONFIGS[FLOAT32_CONFIG])
    for bad in (-1, 1.5, True, "3", None, np.float64(2.0)):
        with pytest.raises(ValueError, match="seed"):
            jaxhighway.reset_from_highway_seed(env, params, bad)
    _, a = jaxhighway.reset_from_highway_seed(env, params, np.int64(7))
    _, b = jaxhighway.reset_from_highway_seed(env, params, 7)
    np.testing.assert_array_equal(a.vehicles.position, b.vehicles.position)


def test_rejects_batched_params_and_mixed_traffic():
    env, params = jaxhighway.make("highway-fast-v0")
    batched = params.replace(ego_spacing=jnp.full((2,), 1.5))
    with pytest.raises(ValueError, match="ego_spacing"):
        jaxhighway.reset_from_highway_seed(env, batched, 0)
    mixed, params = jaxhighway.make(
        "highway-fast-v0", {"other_vehicles_mixture": {"IDMVehicle": 1, "LinearVehicle": 1}}
    )
    with pytest.raises(ValueError, match="other_vehicles_mixture"):
        jaxhighway.reset_from_highway_seed(mixed, params, 0)


def test_does_not_import_highway_env(monkeypatch):
    """No jaxhighway module imports highway_env, and the replay runs with it unimportable."""
    pkg = os.path.dirname(jaxhighway.__file__)
    for fname in sorted(os.listdir(pkg)):
        if not fname.endswith(".py"):
            continue
        with open(os.path.join(pkg, fname)) as fh:
            tree = ast.parse(fh.read(), fname)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                continue
            assert not any(n.split(".")[0] == "highway_env" for n in names), (
                f"jaxhighway/{fname}:{node.lineno} imports highway_env"
            )
    for mod in [m for m in sys.modules if m.split(".")[0] == "highway_env"]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "highway_env", None)  # any import now raises
    env, params = jaxhighway.make(*CONFIGS[FLOAT32_CONFIG])
    obs, state = jaxhighway.reset_from_highway_seed(env, params, 3)
    assert obs.shape == env.observation_shape


@pytest.mark.parametrize(
    "env_id",
    H.slow_except(["merge-v0", "roundabout-v0", "exit-v0", "u-turn-v0", "two-way-v0",
                   "roundabout-generic-v0", "merge-generic-v0"], {6}),
)  # fmt: skip
def test_compiled_seeded_reset_is_the_eager_replay(x64, env_id):
    """The seeded reset's placement and observation, compiled at -O0, give the bits of
    the same functions run op by op (eager ops fuse no multiply-add)."""
    from jaxhighway import seeding
    from jaxhighway.continuous_actions import as_kinematic_controlled
    from jaxhighway.types import EnvState

    env, params = jaxhighway.make(env_id)
    for seed in range(3):
        draws = env.scenario.seed_draws(env, params, seed)
        eager = env.scenario.vehicles(env, params, *draws)
        compiled = seeding._placed(env)(params, *draws)
        for a, b in zip(jax.tree.leaves(compiled), jax.tree.leaves(eager), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        vehicles = as_kinematic_controlled(eager, env.env_config)
        state = EnvState(vehicles, jnp.zeros((), jnp.float64), jnp.zeros((), jnp.int32))
        np.testing.assert_array_equal(
            np.asarray(seeding._observed(env)(state, params)),
            np.asarray(env.observe(state, params)),
        )
