"""Shared helpers for the core-simulator tests.

- highway-env set-up and writing arbitrary states into its vehicles;
- comparisons whose failure messages name the case, the field and both values;
- thin adapters that call jaxhighway kernels with plain slot arrays
  (neighbours, collisions, MOBIL, one `road.act()`).

x64: `jax.enable_x64(True)` is a context manager in jax 0.10 (`jax.experimental.enable_x64`
no longer exists). Inside it, dtype canonicalisation gives float64, `jaxhighway.utils.
float_dtype()` returns float64 and `jaxhighway.make` builds float64 params, so every x64
test makes its env, params and arrays inside the context.
"""

from __future__ import annotations

import contextlib
import types
from collections.abc import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhighway

LANE = ("0", "1")  # highway-env's single road segment


def slow_except(cases: list, keep: set[int]) -> list:
    """Parametrize `cases` with those at the indices in `keep` in the default suite and
    the others under `-m slow` (the default suite's time budget: a few lock-step episodes
    per id by default, every case in the slow run)."""
    return [c if i in keep else pytest.param(*(c if isinstance(c, tuple) else (c,)),
                                             marks=pytest.mark.slow)
            for i, c in enumerate(cases)]  # fmt: skip


# Lock-step episodes in the default suite stop after this many steps (highway-env's own
# 50-vehicle highway-v0 costs ~0.5 s a step); whole episodes: `-m slow`, `python -m parity`.
QUICK_STEPS = 12

# The multi-agent configuration of the issue (highway-env needs tuple actions for it).
MULTI_AGENT = jaxhighway.multi_agent_config(3, 10)
# The PPO tests' tiny setup (IPPO, MAPPO): 2 updates of 2 envs x 8 steps; 3-step episodes,
# so most rollouts hold truncations.
PPO_TINY_SETUP = dict(
    controlled_vehicles=2,
    vehicles_count=3,
    lanes_count=3,
    duration=3,
    num_envs=2,
    num_steps=8,
    total_timesteps=32,
    update_epochs=2,
    num_minibatches=2,
    hidden_sizes=(16,),
)
# The PPO learning tests' setup (IPPO, MAPPO): 2 agents among 4 IDM vehicles on 3 lanes,
# 256 envs x 40 updates of 16 steps (~1 min on 2 CPUs).
PPO_LEARNING_SETUP = dict(
    controlled_vehicles=2,
    vehicles_count=4,
    lanes_count=3,
    num_envs=256,
    total_timesteps=256 * 16 * 40,
    hidden_sizes=(64, 64),
)


# --------------------------------------------------------------------------- precision
@contextlib.contextmanager
def x64() -> Iterator[None]:
    """Run the body with `jax_enable_x64` on (restored afterwards)."""
    with jax.enable_x64(True):
        assert jnp.zeros(()).dtype == jnp.float64
        yield


@contextlib.contextmanager
def precision(name: str) -> Iterator[None]:
    """`"x64"` or `"float32"` (the process default)."""
    if name == "x64":
        with x64():
            yield
    else:
        with jax.enable_x64(False):
            assert jnp.zeros(()).dtype == jnp.float32
            yield


# --------------------------------------------------------------------------- highway-env
def make_hw(env_id: str = "highway-v0", config: dict | None = None, seed: int = 0):
    """A reset highway-env env (the gymnasium wrapper; use `.unwrapped` for state)."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the ids)

    env = gym.make(env_id, config=dict(config or {}))
    env.reset(seed=seed)
    return env


def seeded_reset_against_highway_env(hw, seed: int, atol: float = 1e-12, obs_atol=1e-7):
    """Reset highway-env env `hw` with `seed`, check `jaxhighway.reset_from_highway_seed`
    against `parity.from_highway_env` of it (every state leaf within `atol`, the
    observation within `obs_atol`; 0 means bit-equal) and return jaxhighway's state."""
    from parity import from_highway_env

    obs_hw, _ = hw.reset(seed=seed)
    env, params, want = from_highway_env(hw)
    obs, state = jaxhighway.reset_from_highway_seed(env, params, seed)
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(want), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=atol)
    np.testing.assert_allclose(np.asarray(obs), obs_hw, rtol=0, atol=obs_atol)
    return state


def lane_id(k) -> tuple:
    return (*LANE, int(k))


def set_vehicle(
    road,
    v,
    position=None,
    heading=None,
    speed=None,
    target_lane=None,
    target_speed=None,
    delta=None,
    timer=None,
    crashed=None,
    impact="keep",
) -> None:
    """Overwrite a highway-env vehicle's state and refresh its closest lane, as
    `Vehicle.on_state_update` does after a step."""
    if position is not None:
        v.position = np.array(position, dtype=np.float64)
    if heading is not None:
        v.heading = float(heading)
    if speed is not None:
        v.speed = float(speed)
    if target_lane is not None:
        v.target_lane_index = lane_id(target_lane)
    if target_speed is not None:
        v.target_speed = float(target_speed)
    if delta is not None:
        v.DELTA = float(delta)
    if timer is not None:
        v.timer = float(timer)
    if crashed is not None:
        v.crashed = bool(crashed)
    if not (isinstance(impact, str) and impact == "keep"):
        v.impact = None if impact is None else np.array(impact, dtype=np.float64)
    v.lane_index = road.network.get_closest_lane_index(v.position, v.heading)
    v.lane = road.network.get_lane(v.lane_index)


def slot_of(road, vehicle) -> int:
    """List index of a vehicle in `road.vehicles`, -1 for None."""
    if vehicle is None:
        return -1
    for i, v in enumerate(road.vehicles):
        if v is vehicle:
            return i
    raise AssertionError("vehicle not on the road")


def stack_trees(trees: list):
    """Stack a list of identically structured pytrees along a new leading axis."""
    return jax.tree.map(lambda *xs: jnp.asarray(np.stack([np.asarray(x) for x in xs])), *trees)


# --------------------------------------------------------------------------- comparisons
def _fmt_inputs(inputs: dict | None, idx) -> str:
    if not inputs:
        return ""
    parts = []
    for k, a in inputs.items():
        a = np.asarray(a)
        parts.append(f"{k}={a[idx].tolist() if a.ndim else a.tolist()!r}")
    return "; inputs at that case: " + ", ".join(parts)


def assert_close(
    name: str,
    got,
    want,
    atol: float = 1e-12,
    rtol: float = 1e-12,
    inputs: dict | None = None,
) -> None:
    """|got - want| <= atol + rtol |want| elementwise (equal NaNs/infs pass).

    The message names the field, the number of mismatches, the worst case index and
    both values, plus the inputs at that case.
    """
    got = np.asarray(got, dtype=np.float64)
    want = np.asarray(want, dtype=np.float64)
    assert got.shape == want.shape, f"{name}: shape {got.shape} (jaxhighway) vs {want.shape}"
    with np.errstate(invalid="ignore"):
        same = (got == want) | (np.isnan(got) & np.isnan(want))
        err = np.where(same, 0.0, np.abs(got - want))
        tol = atol + rtol * np.abs(want)
        bad = ~(err <= tol)
    if bad.any():
        excess = np.where(bad, np.nan_to_num(err / np.maximum(tol, 1e-300), nan=np.inf), -1)
        idx = np.unravel_index(int(np.argmax(excess)), bad.shape)
        raise AssertionError(
            f"{name}: {int(bad.sum())}/{bad.size} cases differ beyond atol={atol:g} "
            f"rtol={rtol:g}; worst at case {tuple(int(i) for i in idx)}: "
            f"jaxhighway={got[idx]!r} highway-env={want[idx]!r} "
            f"|diff|={abs(got[idx] - want[idx]):.3g}" + _fmt_inputs(inputs, idx[0])
        )


def assert_bools(
    name: str,
    got,
    want,
    near=None,
    inputs: dict | None = None,
    max_near_fraction: float = 0.01,
) -> None:
    """Booleans equal, except where `near` (within ~1e-9 of a decision threshold)."""
    got = np.asarray(got).astype(bool)
    want = np.asarray(want).astype(bool)
    assert got.shape == want.shape, f"{name}: shape {got.shape} (jaxhighway) vs {want.shape}"
    near = np.zeros_like(got) if near is None else np.asarray(near, bool)
    assert near.mean() <= max_near_fraction, (
        f"{name}: {near.sum()} of {near.size} cases are within the threshold margin; "
        "the test inputs are degenerate"
    )
    bad = (got != want) & ~near
    if bad.any():
        idx = np.unravel_index(int(np.argmax(bad)), bad.shape)
        raise AssertionError(
            f"{name}: {int(bad.sum())}/{bad.size} decisions differ (away from any "
            f"threshold); first at case {tuple(int(i) for i in idx)}: "
            f"jaxhighway={bool(got[idx])} highway-env={bool(want[idx])}"
            + _fmt_inputs(inputs, idx[0])
        )


def assert_equal(name: str, got, want, inputs: dict | None = None) -> None:
    """Exact elementwise equality (ints, bools)."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, f"{name}: shape {got.shape} (jaxhighway) vs {want.shape}"
    bad = got != want
    if bad.any():
        idx = np.unravel_index(int(np.argmax(bad)), bad.shape)
        raise AssertionError(
            f"{name}: {int(bad.sum())}/{bad.size} differ; first at case "
            f"{tuple(int(i) for i in idx)}: jaxhighway={got[idx]!r} highway-env={want[idx]!r}"
            + _fmt_inputs(inputs, idx[0])
        )


def near_threshold(values, thresholds, eps: float = 1e-9):
    """Whether any of `values` (arrays) is within eps of its threshold."""
    out = None
    for v, t in zip(values, thresholds, strict=True):
        m = np.abs(np.asarray(v, np.float64) - t) <= eps
        out = m if out is None else (out | m)
    return out


def hw_is_robust(fn: Callable, args: list, perturb: Callable, eps: float = 1e-9) -> bool:
    """Whether highway-env's discrete result `fn(*args)` is unchanged under +-eps input
    perturbations (`perturb(args, delta)` returns perturbed args): a case is away from
    every decision threshold if so."""
    base = fn(*args)
    for d in (np.array([eps, 0.0]), np.array([-eps, 0.0]), np.array([0.0, eps]),
              np.array([0.0, -eps]), np.array([eps, eps]), np.array([-eps, -eps])):  # fmt: skip
        if fn(*perturb(args, d)) != base:
            return False
    return True


# --------------------------------------------------------------------------- adapters
# jaxhighway kernels called with plain slot arrays, as the highway-env comparisons need.
def jh_neighbours(position, lane, lanes_count: int):
    """(front, rear) slots of every vehicle on query lanes `lane` (valid lane ids), -1
    for none."""
    from jaxhighway import neighbours as nb

    return nb.neighbour_vehicles(position, lane, lanes_count)


def jh_corners(position, heading):
    """(..., 4, 2) rectangle corners in highway-env's polygon order."""
    from jaxhighway.sat import rect_corners

    return rect_corners(position, heading)


def jh_polygons_intersecting(a, b, displacement_a, displacement_b):
    """(intersecting, will_intersect, translation) of rectangles a, b (..., 4, 2)."""
    from jaxhighway.sat import polygons_intersecting

    return polygons_intersecting(a, b, displacement_a, displacement_b)


def jh_rectangles_intersecting(pos_a, heading_a, pos_b, heading_b, displacement_a, displacement_b):
    """`sat.rectangles_intersecting` of vehicles given by centres and headings."""
    import jax.numpy as jnp

    from jaxhighway.sat import rectangles_intersecting

    def direction(h):
        return jnp.stack([jnp.cos(h), jnp.sin(h)], -1)

    return rectangles_intersecting(
        pos_a, direction(heading_a), pos_b, direction(heading_b), displacement_a, displacement_b
    )


def jh_mobil(vehicles, cand_front, cand_rear, old_front, old_rear, params):
    """MOBIL decision of every vehicle for its candidate lane given its neighbours'
    slots (-1: none)."""
    from jaxhighway import idm
    from jaxhighway import mobil as mb

    table = idm.idm_table(vehicles, params)
    self_free = idm.free_road_term(table[:, idm.RATIO], vehicles.delta, params)

    def rows(slots):
        return idm.rows(table, slots), slots >= 0

    def follower_free(slots):
        return idm.free_road_term(idm.rows(table, slots)[..., idm.RATIO], vehicles.delta, params)

    free = (self_free, follower_free(cand_rear), follower_free(old_rear))
    return mb.mobil(
        table, free, (rows(cand_front), rows(cand_rear)), (rows(old_front), rows(old_rear)),
        params,
    )  # fmt: skip


def jh_pair_acceleration(vehicles, decider, ego, front, params):
    """IDM acceleration that vehicle `decider` (its DELTA) predicts for slot `ego` behind
    slot `front` (-1: no ego -> 0, no front -> free road)."""
    from jaxhighway import idm

    table = idm.idm_table(vehicles, params)
    ego_rows, front_rows = idm.rows(table, ego), idm.rows(table, front)
    free = idm.free_road_term(ego_rows[..., idm.RATIO], vehicles.delta[decider], params)
    return idm.acceleration(free, ego_rows, front_rows, ego >= 0, front >= 0, params)


def jh_idm_act(vehicles, params, lanes_count: int):
    """(vehicles with new targets/timers, steering, acceleration) of the traffic for one
    frame; the steering is the lane controller's command towards the new target, as in
    `IDMVehicle.act`."""
    from jaxhighway import mobil as mb
    from jaxhighway import neighbours as nb
    from jaxhighway.controller import steering_control

    order = nb.initial_order(vehicles.position[:, 0])
    index = nb.neighbour_index(vehicles.position, order, lanes_count)
    new, acc = mb.idm_act(vehicles, index, params, lanes_count)
    steering = steering_control(new.position, new.heading, new.speed, new.target_lane_index)
    return new, steering, acc


def hw_state(hw):
    """jaxhighway EnvState of a highway-env env (as `parity.from_highway_env`, without
    building a new env each time)."""
    from jaxhighway.types import EnvState
    from jaxhighway.utils import float_dtype
    from parity.state_translate import vehicles_from_highway_env

    u = hw.unwrapped
    return EnvState(
        vehicles=vehicles_from_highway_env(hw),
        time=jnp.asarray(u.time, float_dtype()),
        steps=jnp.asarray(u.steps, jnp.int32),
    )


# --------------------------------------------------------------------------- shared jits
# Compiling a step takes seconds on CPU: tests share jitted functions per (env id,
# config, precision). Every shared function counts its traces (test_env checks that each
# was traced once).
BUNDLES: dict = {}


class _Counted:
    """A Python function that counts how often jit/vmap trace it."""

    def __init__(self, fn):
        self.fn, self.traces = fn, 0

    def __call__(self, *args):
        self.traces += 1
        return self.fn(*args)


def bundle(env_id: str = "highway-fast-v0", config: dict | None = None):
    """env, params and shared jitted functions for the current precision.

    The default bundle (highway-fast-v0, float32) wraps its functions in
    `chex.assert_max_traces(n=1)`, so any retrace in any test that uses it fails there.
    """
    key = (env_id, repr(config), jax.config.jax_enable_x64)
    if key not in BUNDLES:
        import chex

        import jaxhighway

        env, params = jaxhighway.make(env_id, config)
        if key == ("highway-fast-v0", "None", False):
            wrap = chex.assert_max_traces(n=1)
        else:
            wrap = _Counted

        # Distinct names: chex identifies a function by its definition site and name.
        def step_single(key, state, action, params):
            return env.step_auto_reset(key, state, action, params)

        def step_batched(key, state, action, params):
            return env.step_auto_reset(key, state, action, params)

        def reset_single(key, params):
            return env.reset_env(key, params)

        def reset_batched(key, params):
            return env.reset_env(key, params)

        step, step_b = wrap(step_single), wrap(step_batched)
        reset, reset_b = wrap(reset_single), wrap(reset_batched)
        BUNDLES[key] = types.SimpleNamespace(
            env=env, params=params, counted=[f for f in (step, step_b, reset, reset_b)
                                             if isinstance(f, _Counted)],
            step=jax.jit(step),
            step_b=jax.jit(jax.vmap(step_b, in_axes=(0, 0, 0, None))),
            reset_b=jax.jit(jax.vmap(reset_b, in_axes=(0, None))),
            reset=jax.jit(reset),
        )  # fmt: skip
    return BUNDLES[key]
