"""Checks of `bit_exact` mode, run by tests/test_bit_exact.py in a process started with
`XLA_FLAGS=--xla_cpu_max_isa=AVX` (XLA reads it once, so not in the pytest process).

    XLA_FLAGS=--xla_cpu_max_isa=AVX python tests/bit_exact_checks.py [--quick]

`--quick` (the default suite's) runs a highway and a merge knife-edge and one kinematic
ego; without it every case runs (`pytest -m slow`).
"""

import sys
from fractions import Fraction

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from jaxhighway import numerics  # noqa: E402
from parity.lockstep import run_episode  # noqa: E402

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from helpers import MULTI_AGENT  # noqa: E402

# Seeds where the default float64 mode leaves highway-env's trajectory (random actions;
# parity/DIVERGENCES.md items 2-3): SAT near-tie, the exact 3 m on-lane margin, and the
# low-speed steering gain.
KNIFE_EDGES = [
    ("highway-v0", {}, 130),
    ("highway-fast-v0", {}, 177),
    ("highway-v0", MULTI_AGENT, 15),
    ("highway-v0", MULTI_AGENT, 38),
    ("highway-v0", MULTI_AGENT, 88),
    # merge-v0: the merger stops and reverses behind the obstacle (low-speed steering);
    # a SAT translation at a 2-vector dot that NumPy rounds unfused on some CPUs.
    ("merge-v0", {}, 5),
    ("merge-v0", {}, 27),
    ("merge-v1", {}, 5),
    # roundabout: the ego stops (target speed 0) and its saturated slip angle flips sign.
    ("roundabout-v0", {}, 2),
    ("roundabout-v1", {}, 9),
    ("roundabout-generic-v1", {"roundabout_lanes": 1, "vehicles_count": 25}, 3),
    # A Lidar ray parallel to a rectangle's side: np.dot's +0.0 decides the infinities.
    ("u-turn-v0", {"observation": {"type": "LidarObservation"}}, 9),
]


def check_fma(n: int = 20_000) -> None:
    """The emulated fma is the correctly rounded a*b + c (Python rounds Fractions so)."""
    assert numerics.fma_contraction_off(), "XLA still contracts multiply-adds"
    rng = np.random.default_rng(0)
    scale = 2.0 ** rng.integers(-30, 30, (3, n))
    a, b, c = rng.uniform(-1, 1, (3, n)) * scale
    c[: n // 2] = -(a * b)[: n // 2] * (1 + rng.uniform(-1e-9, 1e-9, n // 2))  # cancellation
    ours = np.asarray(jax.jit(numerics.fma)(a, b, c))
    exact = np.array(
        [float(Fraction(x) * Fraction(y) + Fraction(z)) for x, y, z in zip(a, b, c, strict=True)]
    )
    bad = np.nonzero(ours != exact)[0]
    assert bad.size == 0, f"fma differs at {bad[:5]}: {ours[bad[:5]]} vs {exact[bad[:5]]}"
    assert np.any(ours != a * b + c), "inputs never distinguish fused from unfused"


def check_replay_without_highway_env(seed: int = 130, steps: int = 27) -> None:
    """`reset_from_highway_seed` + bit-exact steps alone give highway-env's trajectory."""
    import gymnasium as gym
    import highway_env  # noqa: F401

    import jaxhighway
    from parity.lockstep import make_policy
    from parity.state_translate import state_from_highway_env

    env, params = jaxhighway.make("highway-v0", bit_exact=True)
    obs, state = jaxhighway.reset_from_highway_seed(env, params, seed)
    hw = gym.make("highway-v0")
    obs_h, _ = hw.reset(seed=seed)
    act, rng = make_policy("random", 1, False), np.random.default_rng(seed)
    step = jax.jit(env.step_env)
    for t in range(steps):
        np.testing.assert_array_equal(np.asarray(obs), obs_h)
        a = act(t, rng)
        obs, state, reward, terminated, truncated, _ = step(jax.random.key(0), state, a, params)
        obs_h, reward_h, terminated_h, truncated_h, _ = hw.step(a)
        ref = state_from_highway_env(hw).vehicles
        for field in ("position", "heading", "speed", "lane_index", "crashed"):
            ours = np.asarray(getattr(state.vehicles, field))
            assert np.array_equal(ours, np.asarray(getattr(ref, field))), (t, field)
        assert float(reward) == reward_h and bool(terminated) == terminated_h, t
        if terminated_h or truncated_h:
            break
    print(f"highway-v0 seed {seed}: replayed from the seed, {t + 1} steps bit-identical")


def check_vmap_matches_single(num_envs: int = 3, steps: int = 5) -> None:
    """Batched host callbacks give each env exactly its unbatched trajectory."""
    import jaxhighway

    env, params = jaxhighway.make("highway-v0", bit_exact=True)
    seeds = range(num_envs)
    states = [jaxhighway.reset_from_highway_seed(env, params, s)[1] for s in seeds]
    batch = jax.tree.map(lambda *xs: jax.numpy.stack(xs), *states)
    actions = np.random.default_rng(0).integers(5, size=(steps, num_envs))
    step = jax.jit(env.step_env)
    vstep = jax.jit(jax.vmap(env.step_env, (None, 0, 0, None)))
    key = jax.random.key(0)
    for t in range(steps):
        batch = vstep(key, batch, actions[t], params)[1]
        states = [step(key, s, actions[t, i], params)[1] for i, s in enumerate(states)]
    for i, s in enumerate(states):
        for a, b in zip(jax.tree.leaves(s), jax.tree.leaves(batch), strict=True):
            assert np.array_equal(np.asarray(a), np.asarray(b)[i]), i
    print(f"vmap over {num_envs} envs: {steps} steps equal to the unbatched ones")


# One per family: the default suite's subset (the others behind `-m slow`).
QUICK_KNIFE_EDGES = [KNIFE_EDGES[i] for i in (0, 5)]


def check_knife_edges(cases=KNIFE_EDGES) -> None:
    for env_id, config, seed in cases:
        r = run_episode(env_id, config, seed, "random", bit_exact=True)
        assert r.first_divergence is None, (env_id, seed, r.mismatches)
        assert not any(r.max_errors.values()), (env_id, seed, r.max_errors)
        print(f"{env_id} {len(config)} keys, seed {seed}: {r.steps} steps bit-identical")


# Kinematic controlled vehicles (ContinuousAction, DiscreteAction): the knife-edge behind a
# crashed continuous ego (DIVERGENCES item 22), the stored speed-capped command, the grid;
# merge-v1's merger stopping behind its obstacle while the ego reverses (item 26).
KINEMATIC_EGOS = [
    ("highway-v0", {**MULTI_AGENT, "action": {"type": "MultiAgentAction",
                    "action_config": {"type": "ContinuousAction"}}}, "gentle", 1),
    ("highway-v0", {"action": {"type": "ContinuousAction", "speed_range": [15, 28],
                               "lateral": False}}, "random", 0),
    ("highway-v0", {"action": {"type": "DiscreteAction", "actions_per_axis": 5}}, "random", 1),
    ("merge-v1", {"action": {"type": "DiscreteAction", "actions_per_axis": 5}}, "random", 0),
]  # fmt: skip


def check_kinematic_egos(cases=KINEMATIC_EGOS) -> None:
    for env_id, config, policy, seed in cases:
        # merge-v0 has no time limit: 40 steps take its knife-edge (step 13)
        r = run_episode(env_id, config, seed, policy, bit_exact=True, max_steps=40)
        assert r.first_divergence is None, (config, seed, r.mismatches)
        assert not any(r.max_errors.values()), (config, seed, r.max_errors)
        kind = config["action"].get("action_config", config["action"])["type"]
        print(f"{env_id} {kind} seed {seed}: {r.steps} steps bit-identical")


def check_lane_kernels() -> None:
    from test_lanes import compare_lane_kernels

    compare_lane_kernels(exact=True, tol=0.0)
    print("lane kernels bit-identical to highway-env's")


if __name__ == "__main__":
    check_fma()
    check_lane_kernels()
    check_replay_without_highway_env()
    check_vmap_matches_single()
    quick = "--quick" in sys.argv[1:]
    check_knife_edges(QUICK_KNIFE_EDGES if quick else KNIFE_EDGES)
    check_kinematic_egos(KINEMATIC_EGOS[:1] if quick else KINEMATIC_EGOS)
    print("ok")
