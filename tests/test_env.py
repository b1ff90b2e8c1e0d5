"""Environment contract: jit/vmap, dtypes, NaN-free rollouts, termination/truncation/
auto-reset semantics, determinism, and the reset (spawn) distribution.

Compiling a step takes several seconds on CPU, so the jitted functions are built once
per (env id, config, precision) in `H.bundle()` and shared by the tests; every shared
function counts its traces and the last test checks each was traced exactly once.
"""

import chex
import helpers as H
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import jaxhighway
from jaxhighway.params import near_split
from jaxhighway.utils import float_dtype

BATCH = 1024


def keys(seed: int, n: int):
    return jax.random.split(jax.random.key(seed), n)


def leaves_equal(a, b) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True)
    )


def assert_finite(tree, what: str) -> None:
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        a = np.asarray(leaf)
        if np.issubdtype(a.dtype, np.floating):
            assert np.isfinite(a).all(), (
                f"{what}: non-finite values in {jax.tree_util.keystr(path)}"
            )


# --------------------------------------------------------------------------- states
def crash_state(state, controlled: int = 0, blocker: int = 1):
    """Put traffic slot `blocker` 6 m ahead of controlled slot `controlled`, in its lane,
    at rest: the controlled vehicle (25 m/s) hits it in the first frame or two."""
    v = state.vehicles
    pos = v.position.at[blocker].set(
        v.position[controlled] + jnp.array([6.0, 0.0], v.position.dtype)
    )
    v = v.replace(
        position=pos,
        speed=v.speed.at[blocker].set(0.0),
        lane_index=v.lane_index.at[blocker].set(v.lane_index[controlled]),
        target_lane_index=v.target_lane_index.at[blocker].set(v.lane_index[controlled]),
    )
    return state.replace(vehicles=v)


def at_time_limit(state, params, policy_frequency: float = 1.0):
    """The state one env step before the time limit."""
    return state.replace(time=(params.duration - 1 / policy_frequency).astype(state.time.dtype))


def set_batch(batch, i, state):
    return jax.tree.map(lambda b, s: b.at[i].set(s), batch, state)


def take(batch, i):
    return jax.tree.map(lambda b: b[i], batch)


# =========================================================================== jit / vmap
def test_jit_compiles_once_per_config():
    """New keys, states, actions and param *values* reuse the compiled step and reset
    (`chex.assert_max_traces(n=1)` on the shared highway-fast-v0 functions, which the
    other tests of this module call too)."""
    b = H.bundle()
    params = b.params
    f = params.duration.dtype
    variants = [
        params,
        params.replace(duration=jnp.asarray(3.0, f)),
        params.replace(collision_reward=jnp.asarray(-5.0, f),
                       initial_lane_id=jnp.asarray(2, jnp.int32),
                       normalize_reward=jnp.asarray(False), ego_spacing=jnp.asarray(1.0, f)),
    ]  # fmt: skip
    for i, p in enumerate(variants):
        obs, state = b.reset(jax.random.key(i), p)
        for t in range(4):
            obs, state, *_ = b.step(
                jax.random.key(10 * i + t), state, jnp.asarray(t % 5, jnp.int32), p
            )
    assert_finite(state, "after param variants")


def test_vmap_over_1024_envs():
    b = H.bundle()
    env, params = b.env, b.params
    obs, state = b.reset_b(keys(0, BATCH), params)
    assert obs.shape == (BATCH, *env.observation_shape) and obs.dtype == jnp.float32
    chex.assert_tree_shape_prefix(state, (BATCH,))
    rng = np.random.default_rng(0)
    for t in range(3):
        actions = jnp.asarray(rng.integers(0, 5, BATCH), jnp.int32)
        obs, state, reward, terminated, truncated, info = b.step_b(
            keys(100 + t, BATCH), state, actions, params
        )
    chex.assert_shape([reward, terminated, truncated], (BATCH,))
    assert obs.shape == (BATCH, *env.observation_shape)
    assert_finite((obs, state, reward), "1024-env step")
    assert len(np.unique(np.asarray(state.vehicles.position[:, 0, 0]))) > BATCH // 2, (
        "envs not independent"
    )


def test_long_random_rollout_has_no_nan():
    """1024 highway-fast-v0 envs for 36 steps (auto-resets at the 30 s limit and after
    crashes): everything stays finite, rewards in [0, 1], time within the limit."""
    b = H.bundle()
    params = b.params
    obs, state = b.reset_b(keys(1, BATCH), params)
    rng = np.random.default_rng(1)
    n_term = n_trunc = 0
    for t in range(36):
        actions = jnp.asarray(rng.integers(0, 5, BATCH), jnp.int32)
        obs, state, reward, terminated, truncated, info = b.step_b(
            keys(1000 + t, BATCH), state, actions, params
        )
        assert_finite((obs, state, reward, info), f"rollout step {t}")
        r = np.asarray(reward)
        assert (r >= 0).all() and (r <= 1).all(), f"step {t}: reward outside [0, 1]"
        assert (np.asarray(state.time) < float(params.duration)).all()
        assert (np.asarray(state.vehicles.speed) <= 40.0 + 1e-3).all()
        n_term += int(np.sum(terminated))
        n_trunc += int(np.sum(truncated))
    assert n_term > 50 and n_trunc > 20, (n_term, n_trunc)


def test_highway_v0_random_rollout_has_no_nan():
    b = H.bundle("highway-v0")
    obs, state = b.reset(jax.random.key(2), b.params)
    rng = np.random.default_rng(2)
    for t in range(45):
        obs, state, reward, terminated, truncated, info = b.step(
            jax.random.key(t), state, jnp.asarray(rng.integers(0, 5), jnp.int32), b.params
        )
        assert_finite((obs, state, reward), f"highway-v0 step {t}")
        assert 0 <= float(reward) <= 1


# =========================================================================== dtypes
def test_reset_and_step_leaves_share_dtypes_and_short_rollout(precision):
    """In float32 and with jax_enable_x64 on: reset and step give the same state pytree
    (structure, shapes, dtypes); a 35-step rollout (through one time-limit reset) stays
    finite."""
    b = H.bundle()
    f = float_dtype()
    assert f == (jnp.float64 if precision == "x64" else jnp.float32)
    obs0, state0 = b.reset(jax.random.key(3), b.params)
    assert all(leaf.dtype == f for leaf in jax.tree.leaves(b.params)
               if jnp.issubdtype(leaf.dtype, jnp.floating))  # fmt: skip
    assert state0.vehicles.position.dtype == f and state0.time.dtype == f
    state = state0
    rng = np.random.default_rng(3)
    for t in range(35):
        obs, state, reward, terminated, truncated, info = b.step(
            jax.random.key(t), state, jnp.asarray(rng.integers(0, 5), jnp.int32), b.params
        )
        assert_finite((obs, state, reward, info), f"[{precision}] step {t}")
    assert jax.tree.structure(state) == jax.tree.structure(state0)
    for a, c in zip(jax.tree.leaves(state0), jax.tree.leaves(state), strict=True):
        assert a.dtype == c.dtype and a.shape == c.shape, (a.dtype, c.dtype, a.shape, c.shape)
    assert obs.dtype == obs0.dtype == jnp.float32 and obs.shape == obs0.shape
    assert reward.dtype == f and reward.shape == ()
    assert terminated.dtype == truncated.dtype == jnp.bool_
    assert info["final_observation"].dtype == jnp.float32


# =========================================================================== termination
def test_termination_truncation_auto_reset(precision):
    """crash -> terminated; time limit -> truncated; both together; after a done step the
    state is a fresh episode (time 0) and final_observation is the pre-reset obs."""
    b = H.bundle()
    env, params = b.env, b.params
    idle = jnp.asarray(1, jnp.int32)
    _, base = b.reset(jax.random.key(4), params)
    cases = {
        "running": (base, False, False),
        "crash": (crash_state(base), True, False),
        "time_limit": (at_time_limit(base, params), False, True),
        "crash_at_time_limit": (at_time_limit(crash_state(base), params), True, True),
    }
    for name, (state, want_term, want_trunc) in cases.items():
        obs, new, reward, terminated, truncated, info = b.step(
            jax.random.key(5), state, idle, params
        )
        assert bool(terminated) == want_term and bool(truncated) == want_trunc, (
            name,
            terminated,
            truncated,
        )
        done = want_term or want_trunc
        final = np.asarray(info["final_observation"])
        if done:
            assert float(new.time) == 0.0 and int(new.steps) == 0, (name, new.time)
            assert not np.asarray(new.vehicles.crashed).any(), name
            np.testing.assert_array_equal(np.asarray(new.vehicles.speed)[env.controlled], 25.0)
            assert not np.array_equal(final, np.asarray(obs)), f"{name}: final_observation == obs"
            # The returned obs is the new episode's first observation (up to the ~1e-8
            # rounding jit introduces in the normalisation).
            np.testing.assert_allclose(np.asarray(obs), np.asarray(env.observe(new)), atol=1e-6)
        else:
            assert float(new.time) == float(state.time) + 1.0, name
            np.testing.assert_array_equal(final, np.asarray(obs))
        if want_term:
            # highway-env's normalised reward with the collision penalty.
            assert float(reward) < 0.5
            assert bool(info["crashed"])


def test_termination_semantics_under_jit_and_vmap():
    b = H.bundle()
    params = b.params
    obs, batch = b.reset_b(keys(6, BATCH), params)
    specials = {
        0: (crash_state(take(batch, 0)), True, False),
        1: (at_time_limit(take(batch, 1), params), False, True),
        2: (at_time_limit(crash_state(take(batch, 2)), params), True, True),
    }
    for i, (s, _, _) in specials.items():
        batch = set_batch(batch, i, s)
    actions = jnp.ones(BATCH, jnp.int32)
    obs, new, reward, terminated, truncated, info = b.step_b(keys(7, BATCH), batch, actions, params)
    term, trunc = np.asarray(terminated), np.asarray(truncated)
    time = np.asarray(new.time)
    final = np.asarray(info["final_observation"])
    for i, (_, want_term, want_trunc) in specials.items():
        assert term[i] == want_term and trunc[i] == want_trunc, (i, term[i], trunc[i])
        assert time[i] == 0.0
        assert not np.array_equal(final[i], np.asarray(obs[i]))
    rest = np.arange(BATCH) >= 3
    done = term | trunc
    # Untouched envs: 1 s into the episode; they reset only if they crashed by themselves.
    assert (time[rest & ~done] == 1.0).all() and (time[rest & done] == 0.0).all()
    same = np.all(final == np.asarray(obs), axis=(1, 2))
    np.testing.assert_array_equal(same[rest], ~done[rest])


def test_multi_agent_termination_agent_0_mode():
    """K = 3 (highway-env semantics): the episode ends when agent 0 crashes; the other
    agents are then truncated. Another agent crashing terminates it alone."""
    b = H.bundle("highway-v0", H.MULTI_AGENT)
    env, params = b.env, b.params
    assert env.num_agents == 3
    c = [int(i) for i in env.controlled]
    idle = jnp.ones(3, jnp.int32)
    _, base = b.reset(jax.random.key(8), params)
    obs, new, reward, term, trunc, info = b.step(
        jax.random.key(9), crash_state(base, c[1], c[1] + 1), idle, params
    )
    assert np.asarray(term).tolist() == [False, True, False], term
    assert not np.asarray(trunc).any() and float(new.time) == 1.0
    assert obs.shape == (3, *env.observation_shape[1:]) and reward.shape == (3,)
    obs, new, reward, term, trunc, info = b.step(
        jax.random.key(9), crash_state(base, c[0], c[0] + 1), idle, params
    )
    term, trunc = np.asarray(term), np.asarray(trunc)
    assert term[0] and float(new.time) == 0.0
    np.testing.assert_array_equal(trunc[1:], ~term[1:])


# =========================================================================== determinism
def _trajectory(step, reset, params, seed, actions):
    obs, state = reset(jax.random.key(seed), params)
    out = [(obs, state)]
    for t, a in enumerate(actions):
        obs, state, reward, term, trunc, _ = step(jax.random.key(seed * 1000 + t), state, a, params)
        out.append((obs, state, reward, term, trunc))
    return out


def test_same_key_gives_identical_trajectory():
    b = H.bundle()
    actions = [jnp.asarray(a, jnp.int32) for a in np.random.default_rng(10).integers(0, 5, 35)]
    first = _trajectory(b.step, b.reset, b.params, 11, actions)
    second = _trajectory(b.step, b.reset, b.params, 11, actions)
    assert leaves_equal(first, second)
    other = _trajectory(b.step, b.reset, b.params, 12, actions[:2])
    assert not leaves_equal(first[0], other[0])


def test_trajectory_does_not_depend_on_batch_size():
    """env i of a 1024-env batch follows exactly the trajectory it follows alone."""
    b = H.bundle()
    params = b.params
    T = 12
    rng = np.random.default_rng(13)
    actions = rng.integers(0, 5, (T, BATCH)).astype(np.int32)
    reset_keys = keys(14, BATCH)
    step_keys = [keys(15 + t, BATCH) for t in range(T)]
    obs, state = b.reset_b(reset_keys, params)
    batched = [(obs, state)]
    for t in range(T):
        obs, state, reward, term, trunc, _ = b.step_b(
            step_keys[t], state, jnp.asarray(actions[t]), params
        )
        batched.append((obs, state, reward, term, trunc))
    for i in (0, 1, 517, BATCH - 1):
        obs, state = b.reset(reset_keys[i], params)
        single = [(obs, state)]
        for t in range(T):
            obs, state, reward, term, trunc, _ = b.step(
                step_keys[t][i], state, jnp.asarray(actions[t, i]), params
            )
            single.append((obs, state, reward, term, trunc))
        for t, (s, bt) in enumerate(zip(single, batched, strict=True)):
            sl = jax.tree_util.tree_leaves_with_path(s)
            bl = [leaf[i] for leaf in jax.tree.leaves(bt)]
            for (path, x), y in zip(sl, bl, strict=True):
                x, y = np.asarray(x), np.asarray(y)
                where = f"env {i} step {t} {jax.tree_util.keystr(path)}"
                np.testing.assert_array_equal(x, y, err_msg=where)


def test_batched_observation_is_bit_identical_to_unbatched():
    b = H.bundle()
    reset_keys = keys(16, BATCH)
    obs_b, _ = b.reset_b(reset_keys, b.params)
    for i in (0, 1, BATCH - 1):
        obs, _ = b.reset(reset_keys[i], b.params)
        np.testing.assert_array_equal(np.asarray(obs_b[i]), np.asarray(obs))


# =========================================================================== reset statistics
def _spacing_factor(params, is_controlled):
    return np.where(is_controlled, float(params.ego_spacing), 1 / float(params.vehicles_density))


def _normalized_gaps(state, env, params):
    """Spawn gaps divided by spacing (12 + v) exp(-5/40 lanes): U(0.9, 1.1) each."""
    v = state.vehicles
    x = np.asarray(v.position[..., 0])
    speed = np.asarray(v.speed)
    is_c = np.asarray(v.is_controlled)
    lanes = env.env_config.lanes_count
    offset = _spacing_factor(params, is_c) * (12 + speed) * np.exp(-5 / 40 * lanes)
    first = x[:, 0] / offset[:, 0] - 3.0
    rest = np.diff(x, axis=1) / offset[:, 1:]
    return np.concatenate([first[:, None], rest], axis=1)


def _assert_uniform(name, samples, lo, hi, tol=1e-9):
    samples = np.asarray(samples, np.float64).ravel()
    assert samples.min() >= lo - tol and samples.max() <= hi + tol, (
        name,
        samples.min(),
        samples.max(),
    )
    p = stats.kstest(samples, "uniform", args=(lo, hi - lo)).pvalue
    assert p > 1e-4, f"{name}: KS p={p:.3g} against U({lo}, {hi}) over {samples.size} samples"


@pytest.mark.parametrize("env_id,config", [
    ("highway-v0", None),
    ("highway-fast-v0", None),
    ("highway-v0", {"controlled_vehicles": 3, "vehicles_count": 50, "vehicles_density": 1.5,
                    "ego_spacing": 2.5}),
    ("highway-v0", {"initial_lane_id": 2, "lanes_count": 5}),
], ids=["highway-v0", "highway-fast-v0", "K=3", "initial_lane_id"])  # fmt: skip
def test_reset_statistics_match_spawn_distribution(env_id, config, x64):
    env, params = jaxhighway.make(env_id, config)
    c = env.env_config
    n_envs = 3000
    obs, state = jax.jit(jax.vmap(env.reset_env, (0, None)))(keys(20, n_envs), params)
    v = jax.tree.map(np.asarray, state.vehicles)
    is_c = v.is_controlled[0]
    # Controlled slots: interleaved creation order, as highway-env (ego, its traffic, ...).
    bins = near_split(c.vehicles_count, c.controlled_vehicles)
    want_slots = np.cumsum([0] + [b_ + 1 for b_ in bins[:-1]])
    np.testing.assert_array_equal(np.flatnonzero(is_c), want_slots)
    np.testing.assert_array_equal(env.controlled, want_slots)
    assert (v.is_controlled == is_c).all()
    hw = H.make_hw(env_id, config)
    u = hw.unwrapped
    assert [u.road.vehicles.index(cv) for cv in u.controlled_vehicles] == want_slots.tolist()
    # Controlled vehicles: speed 25, target 25 (index 1), on their lane centre.
    assert (v.speed[:, is_c] == 25.0).all() and (v.target_speed[:, is_c] == 25.0).all()
    assert (v.speed_index[:, is_c] == 1).all()
    # Everyone: heading 0, y = 4 lane, target lane = lane, not crashed, no impact.
    assert (v.heading == 0).all() and not v.crashed.any() and not v.has_impact.any()
    np.testing.assert_array_equal(v.position[..., 1], 4.0 * v.lane_index)
    np.testing.assert_array_equal(v.target_lane_index, v.lane_index)
    # x strictly increasing in slot order (everyone spawns ahead of the previous one).
    assert (np.diff(v.position[..., 0], axis=1) > 0).all()
    # Gaps, speeds, DELTA: uniform on their ranges.
    _assert_uniform("spawn gap factor", _normalized_gaps(state, env, params), 0.9, 1.1)
    _assert_uniform("traffic speed", v.speed[:, ~is_c], 21.0, 24.0)
    _assert_uniform("traffic DELTA", v.delta[:, ~is_c], 3.5, 4.5)
    assert (v.target_speed[:, ~is_c] == v.speed[:, ~is_c]).all()
    # IDM timers: the deterministic phase (x + y) pi mod 1.
    timer = np.mod((v.position[..., 0] + v.position[..., 1]) * np.pi, 1.0)
    np.testing.assert_allclose(v.timer[:, ~is_c], timer[:, ~is_c], atol=1e-9)
    # Lanes: uniform (controlled: initial_lane_id when given).
    lanes = v.lane_index[:, ~is_c] if c.controlled_vehicles else v.lane_index
    counts = np.bincount(lanes.ravel(), minlength=c.lanes_count)
    p = stats.chisquare(counts).pvalue
    assert p > 1e-4, f"traffic lanes not uniform: counts {counts}, p={p:.3g}"
    lane_id = int(params.initial_lane_id)
    if lane_id >= 0:
        assert (v.lane_index[:, is_c] == lane_id).all()
    else:
        counts = np.bincount(v.lane_index[:, is_c].ravel(), minlength=c.lanes_count)
        assert stats.chisquare(counts).pvalue > 1e-4, counts


def test_reset_distribution_matches_highway_env_resets(x64):
    """Two-sample tests of jaxhighway's resets against highway-env's own (fast-v0)."""
    env, params = jaxhighway.make("highway-fast-v0")
    _, state = jax.jit(jax.vmap(env.reset_env, (0, None)))(keys(21, 3000), params)
    v = jax.tree.map(np.asarray, state.vehicles)
    hw = H.make_hw("highway-fast-v0")
    u = hw.unwrapped
    hx, hspeed, hlane, hdelta = [], [], [], []
    for seed in range(250):
        hw.reset(seed=seed)
        hx.append([veh.position[0] for veh in u.road.vehicles])
        hspeed.append([veh.speed for veh in u.road.vehicles[1:]])
        hlane.append([veh.lane_index[2] for veh in u.road.vehicles])
        hdelta.append([veh.DELTA for veh in u.road.vehicles[1:]])
    hx = np.array(hx)
    for name, a, b in [
        ("ego x", v.position[:, 0, 0], hx[:, 0]),
        ("traffic x", v.position[:, 1:, 0].ravel(), hx[:, 1:].ravel()),
        ("last vehicle x", v.position[:, -1, 0], hx[:, -1]),
        ("traffic speed", v.speed[:, 1:].ravel(), np.ravel(hspeed)),
        ("DELTA", v.delta[:, 1:].ravel(), np.ravel(hdelta)),
        ("first gap", v.position[:, 1, 0] - v.position[:, 0, 0], hx[:, 1] - hx[:, 0]),
    ]:
        p = stats.ks_2samp(a, b).pvalue
        assert p > 1e-4, f"{name}: two-sample KS p={p:.3g} (jaxhighway vs highway-env)"
    table = np.stack([np.bincount(v.lane_index.ravel(), minlength=3),
                      np.bincount(np.ravel(hlane), minlength=3)])  # fmt: skip
    assert stats.chi2_contingency(table).pvalue > 1e-4, table


@pytest.mark.slow
@pytest.mark.parity
def test_random_policy_episode_statistics_match_highway_env():
    """Random meta-actions on highway-fast-v0 (float32): episode length, crash rate and
    return match highway-env's (two-sample KS / two-proportion; ~1 min: -m slow)."""
    b = H.bundle()
    env, params = b.env, b.params
    n = BATCH
    step = jax.jit(jax.vmap(env.step_env, (0, 0, 0, None)))
    _, state = b.reset_b(keys(30, n), params)
    rng = np.random.default_rng(30)
    length, crashed, ret = np.full(n, -1), np.zeros(n, bool), np.zeros(n)
    for t in range(30):
        a = jnp.asarray(rng.integers(0, 5, n), jnp.int32)
        _, state, r, te, tr, _ = step(keys(31, n), state, a, params)
        te, tr, alive = np.asarray(te), np.asarray(tr), length < 0
        ret[alive] += np.asarray(r)[alive]
        end = alive & (te | tr)
        length[end], crashed[end & te] = t + 1, True
    hw = H.make_hw("highway-fast-v0")
    h_len, h_crash, h_ret = [], [], []
    for ep in range(250):
        hw.reset(seed=5000 + ep)
        steps, total = 0, 0.0
        while True:
            _, r, te, tr, _ = hw.step(int(rng.integers(5)))
            steps, total = steps + 1, total + r
            if te or tr:
                break
        h_len.append(steps)
        h_crash.append(te)
        h_ret.append(total)
    assert stats.ks_2samp(length, h_len).pvalue > 1e-3, (length.mean(), np.mean(h_len))
    assert stats.ks_2samp(ret, h_ret).pvalue > 1e-3, (ret.mean(), np.mean(h_ret))
    table = [[crashed.sum(), (~crashed).sum()], [sum(h_crash), len(h_crash) - sum(h_crash)]]
    assert stats.chi2_contingency(table).pvalue > 1e-3, table


# =========================================================================== trace counts
def test_shared_functions_were_traced_once():
    """Every shared jitted function of this module compiled exactly once, across all the
    keys, states, actions and parameter values the tests above fed it."""
    for key, b in H.BUNDLES.items():
        for fn in b.counted:
            assert fn.traces <= 1, f"{key}: a shared function was traced {fn.traces} times"


def test_state_validates_after_reset_and_step():
    env, params = jaxhighway.make("highway-v0", jaxhighway.multi_agent_config(3, 10))
    _, state = env.reset(jax.random.key(0), params)
    state.vehicles.validate()
    _, state, *_ = env.step(jax.random.key(1), state, jnp.array([0, 3, 2]), params)
    state.vehicles.validate()
    assert state.vehicles.speed.shape == (env.env_config.num_vehicles,)
