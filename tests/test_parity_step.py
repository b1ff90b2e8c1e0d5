"""Lock-step parity with highway-env (x64): read highway-env's state into jaxhighway
(`parity.from_highway_env`), step both with the same action, and compare every vehicle's
position/heading/speed (1e-6 m), lane/target lane/crashed (exact), the observation (1e-6),
agent 0's reward (1e-9), terminated and truncated.

After the initial read, jaxhighway runs closed-loop on its own state (the same actions);
every step is compared with highway-env. Failure messages name the config, seed, step,
vehicle slot, field and both values.
"""

import helpers as H
import jax
import numpy as np
import pytest

from parity import from_highway_env

pytestmark = [pytest.mark.usefixtures("x64"), pytest.mark.parity]

CASES = {
    # one seed per config on highway-env's 50-vehicle highway (~0.5 s a step); more: the
    # -m slow test below and python -m parity
    "highway-v0": ("highway-v0", {}, [0], 10),
    "highway-fast-v0": ("highway-fast-v0", {}, [0, 1, 2], 10),
    # A short time limit, so that truncation happens inside the compared window.
    "highway-fast-v0-duration-6": ("highway-fast-v0", {"duration": 6}, [3], 8),
    "multi-agent-K3": ("highway-v0", H.MULTI_AGENT, [0], 10),
    # Single-agent action and observation with 2 controlled vehicles: highway-env drives,
    # observes and rewards the first; the second keeps its targets.
    "two-controlled-single-action": (
        "highway-v0",
        {"controlled_vehicles": 2, "vehicles_count": 10},
        [0],
        10,
    ),
}

POS_TOL = 1e-6  # [m]; also used for heading [rad] and speed [m/s]
OBS_TOL = 1e-6
REWARD_TOL = 1e-9

_STEP = {}


def _compare_vehicles(where, got, want):
    errors = []
    for field in ("position", "heading", "speed"):
        g, w = np.asarray(getattr(got, field)), np.asarray(getattr(want, field))
        diff = np.abs(g - w).reshape(g.shape[0], -1).max(axis=1)
        for slot in np.flatnonzero(~(diff <= POS_TOL)):
            errors.append(f"{where} slot {slot} {field}: jaxhighway={g[slot].tolist()} "
                          f"highway-env={w[slot].tolist()} (|diff| {diff[slot]:.3g})")  # fmt: skip
    for field in ("lane_index", "target_lane_index", "crashed"):
        g, w = np.asarray(getattr(got, field)), np.asarray(getattr(want, field))
        for slot in np.flatnonzero(g != w):
            errors.append(
                f"{where} slot {slot} {field}: jaxhighway={g[slot]} highway-env={w[slot]}"
            )
    return errors


@pytest.mark.parametrize("case", list(CASES))
def test_lockstep_against_highway_env(case):
    env_id, config, seeds, n_steps = CASES[case]
    _lockstep(case, env_id, config, seeds, n_steps)


@pytest.mark.slow
@pytest.mark.parity
@pytest.mark.parametrize("case", ["highway-v0", "highway-fast-v0", "multi-agent-K3"])
def test_full_episode_lockstep_against_highway_env(case):
    """Whole episodes (40 / 30 env steps, through crashes) for 5 more seeds each
    (minutes: run with -m slow)."""
    env_id, config, _, _ = CASES[case]
    n_steps = 30 if env_id == "highway-fast-v0" else 40
    _lockstep(case, env_id, config, list(range(10, 15)), n_steps)


def _lockstep(case, env_id, config, seeds, n_steps):
    compared = crashes = truncations = 0
    for seed in seeds:
        hw = H.make_hw(env_id, config, seed=seed)
        env, params, state = from_highway_env(hw)
        key = env.env_config  # one compilation per static config (seeds, durations share it)
        if key not in _STEP:
            _STEP[key] = jax.jit(env.step_env)
        step = _STEP[key]
        u = hw.unwrapped
        obs0 = (
            np.stack(u.observation_type.observe())
            if env.multi_agent
            else u.observation_type.observe()
        )
        H.assert_close(
            f"[{case} seed {seed}] reset obs", env.observe(state), obs0, atol=OBS_TOL, rtol=0
        )
        rng = np.random.default_rng(seed)
        for t in range(n_steps):
            if env.multi_agent:
                action = tuple(int(a) for a in rng.integers(5, size=env.num_agents))
            else:
                action = int(rng.integers(5))
            obs_h, r_h, te_h, tr_h, _ = hw.step(action)
            obs, new, r, te, tr, info = step(jax.random.key(0), state, np.asarray(action), params)
            ref = H.hw_state(hw)
            where = f"[{case} seed {seed}] step {t} (action {action})"
            errors = _compare_vehicles(where, new.vehicles, ref.vehicles)
            obs_h = np.stack(obs_h) if env.multi_agent else np.asarray(obs_h)
            d_obs = np.abs(np.asarray(obs) - obs_h)
            if not (d_obs <= OBS_TOL).all():
                idx = np.unravel_index(int(np.argmax(d_obs)), d_obs.shape)
                errors.append(f"{where} obs{list(idx)}: jaxhighway={float(np.asarray(obs)[idx])} "
                              f"highway-env={float(obs_h[idx])}")  # fmt: skip
            r0 = float(np.asarray(r).reshape(-1)[0])
            if not abs(r0 - r_h) <= REWARD_TOL:
                errors.append(f"{where} reward (agent 0): jaxhighway={r0!r} highway-env={r_h!r}")
            for name, g, w in (("terminated", te, te_h), ("truncated", tr, tr_h)):
                g0 = bool(np.asarray(g).reshape(-1)[0])
                if g0 != bool(w):
                    errors.append(f"{where} {name} (agent 0): jaxhighway={g0} highway-env={w}")
            if float(new.time) != u.time or int(new.steps) != u.steps:
                errors.append(f"{where} time/steps: jaxhighway={float(new.time)}/{int(new.steps)} "
                              f"highway-env={u.time}/{u.steps}")  # fmt: skip
            assert not errors, "\n".join(errors[:20])
            compared += 1
            crashes += int(bool(te_h))
            truncations += int(bool(tr_h))
            state = new  # closed loop: jaxhighway continues from its own state
    assert compared == len(seeds) * n_steps
    if case == "highway-fast-v0-duration-6":
        assert truncations >= 1
    return compared, crashes, truncations


def test_changed_behaviour_constants_are_read_and_followed(monkeypatch):
    """IDM/MOBIL class constants changed in highway-env reach jaxhighway's params through
    `from_highway_env`, and lock-step stays within tolerance with them."""
    from highway_env.vehicle.behavior import IDMVehicle

    from parity.lockstep import run_episode

    changed = {"POLITENESS": 0.5, "LANE_CHANGE_DELAY": 0.5, "TIME_WANTED": 1.0,
               "COMFORT_ACC_MAX": 2.0, "DELTA_RANGE": [3.0, 5.0]}  # fmt: skip
    for name, value in changed.items():
        monkeypatch.setattr(IDMVehicle, name, value)
    _, params, _ = from_highway_env(H.make_hw("highway-fast-v0", {}, seed=0))
    assert float(params.mobil.politeness) == 0.5 and float(params.mobil.lane_change_delay) == 0.5
    assert float(params.idm.time_wanted) == 1.0 and float(params.idm.comfort_acc_max) == 2.0
    assert np.asarray(params.idm.delta_range).tolist() == [3.0, 5.0]
    for seed in (0, 1):
        result = run_episode("highway-fast-v0", {}, seed, "random", until_truncated=True)
        assert result.first_divergence is None and result.first_over_tolerance is None, result
