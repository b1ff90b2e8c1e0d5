"""`python -m parity.statistics`: float32 statistical equivalence over many random-policy episodes.

float32 jaxhighway drifts from highway-env after ~10-30 steps (`python -m parity --float32`);
this checks that the *distribution* of episodes is still highway-env's. Per config it runs
N episodes (one per env, vmapped, until every env has finished its first episode) with
uniformly random meta-actions, three times:

* **f32**: float32, the `jax.random` reset, actions A;
* **f64-paired**: float64 from the *same* initial states (the float32 spawn, cast exactly to
  float64) and the same actions A: paired with f32, episode by episode, so the difference
  is float32 arithmetic in the dynamics and nothing else;
* **f64**: float64, independent `jax.random` resets and independent actions: an independent
  sample for the two-sample tests.

float64 jaxhighway stands in for highway-env: it follows highway-env to ~1e-11 m over full
episodes (`python -m parity`), so at this sample size its episodes are highway-env's. With
`--highway-env-episodes M`, real highway-env is also run (M episodes of the first config,
seeds 0..M-1, random actions), compared two-sample against f32, and paired against
jaxhighway f32 and f64 started from `reset_from_highway_seed` with the same actions.

Per episode (ego = controlled vehicle 0): crashed (the episode ended by agent 0's crash),
length (env steps to the end of the episode), lane changes (steps at which the ego's
`lane_index`, its closest lane, differs from the step before, the spawn lane counting as
step 0), return (sum of agent 0's rewards), and the mean over its steps of the ego speed and
of the headway. Headway: after each step, the longitudinal centre distance
x_front - x_ego to the nearest vehicle ahead (x_front > x_ego) whose `lane_index` equals the
ego's, capped at 200 m (PERCEPTION_DISTANCE, also the x normalisation range); 200 means
"nobody ahead within 200 m". Per-step speed and headway values are histogrammed.

Tests (scipy.stats): two-proportion z-test and Fisher's exact test for the crash rate;
two-sample KS, Mann-Whitney U and a chi-square homogeneity test on the counts (sparse bins
merged to expected counts >= 5) for length and lane changes; two-sample KS for the
per-episode mean speed, mean headway and return. Per-step histograms get a chi-square
homogeneity p-value too, but steps within an episode are correlated, so that test overstates
the sample size: it is reported as descriptive (with the total variation distance), and the
per-episode means carry the inference. Paired (f32 vs f64-paired): fraction of episodes with
the same crash flag / length / lane-change count, McNemar's exact test for the crash flag,
and paired mean differences (95% CI) with Wilcoxon signed-rank p-values. Effect sizes are
differences (float32 - float64) with normal 95% CIs.

    python -m parity.statistics --episodes 10000 --highway-env-episodes 300

writes parity/results/float32_stats.{json,md}.
"""

import argparse
import json
import math
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

import jaxhighway
from jaxhighway.constants import PERCEPTION_DISTANCE
from parity.stat_report import command_line, to_markdown, write_results
from parity.stat_tests import (
    _f,
    chi2_homogeneity,
    counts_of,
    episode_histograms,
    mean_diff,
    permutation_chi2,
    proportion_test,
)

CONFIGS = {
    "highway-v0": ("highway-v0", {}),
    "highway-fast-v0": ("highway-fast-v0", {}),
    "multi-agent": ("highway-v0", jaxhighway.multi_agent_config(3, 10)),
}
HEADWAY_CAP = float(PERCEPTION_DISTANCE)  # [m]
SPEED_BINS = np.arange(0.0, 40.5, 0.5)  # [m/s]
HEADWAY_BINS = np.append(np.arange(0.0, HEADWAY_CAP, 5.0), [HEADWAY_CAP - 1e-6, HEADWAY_CAP])


# --------------------------------------------------------------------------- rollouts
def max_steps(params, env) -> int:
    c = env.env_config
    return int(math.ceil(float(params.duration) * c.policy_frequency - 1e-9))


def headway(vehicles, ego: int, cap: float = HEADWAY_CAP):
    """Distance to the nearest vehicle ahead on the ego's lane (closest lane), capped."""
    x = vehicles.position[:, 0]
    dx = x - x[ego]
    n = x.shape[0]
    ahead = (vehicles.lane_index == vehicles.lane_index[ego]) & (dx > 0) & (jnp.arange(n) != ego)
    return jnp.minimum(jnp.min(jnp.where(ahead, dx, jnp.inf)), cap)


def make_rollout(env, steps: int):
    """Jitted (states, actions (B, steps, K), params) -> per-step records of the first episode.

    Each env is stepped with `step_env` until its first episode ends (done masks later
    steps; the batch stops once every env is done).
    """
    ego = int(env.controlled[0])
    f = jaxhighway.utils.float_dtype()

    def one(state, actions, params):
        t0 = state.vehicles.lane_index[ego]
        rec = {
            "speed": jnp.zeros(steps, f),
            "headway": jnp.zeros(steps, f),
            "lane": jnp.zeros(steps, jnp.int32),
            "reward": jnp.zeros(steps, f),
        }
        carry = (state, jnp.zeros((), jnp.int32), jnp.zeros((), bool), jnp.zeros((), bool), rec)

        def cond(c):
            return (~c[2]) & (c[1] < steps)

        def body(c):
            state, t, _, _, rec = c
            a = actions[t] if env.env_config.multi_agent_action else actions[t, 0]
            _, state, reward, _, _, info = env.step_env(None, state, a, params)
            v = state.vehicles
            r0 = jnp.reshape(reward, (-1,))[0]
            rec = {
                "speed": rec["speed"].at[t].set(v.speed[ego]),
                "headway": rec["headway"].at[t].set(headway(v, ego)),
                "lane": rec["lane"].at[t].set(v.lane_index[ego]),
                "reward": rec["reward"].at[t].set(r0),
            }
            crashed = info["episode_terminated"]
            return state, t + 1, info["done"], crashed, rec

        _, length, _, crashed, rec = jax.lax.while_loop(cond, body, carry)
        return {**rec, "length": length, "crashed": crashed, "lane0": t0}

    return jax.jit(
        jax.vmap(one, in_axes=(0, 0, None)), compiler_options=jaxhighway.compiler_options()
    )


def cast_state(state, dtype):
    """The same state with every float leaf cast to `dtype` (exact float32 -> float64)."""

    def cast(x):
        x = np.asarray(x)
        return jnp.asarray(x.astype(dtype) if np.issubdtype(x.dtype, np.floating) else x)

    return jax.tree.map(cast, state)


def episode_metrics(rec: dict) -> dict:
    """Per-episode metrics and per-step samples from stacked rollout records (NumPy)."""
    rec = {k: np.asarray(v) for k, v in rec.items()}
    length = rec["length"].astype(np.int64)
    steps = rec["speed"].shape[1]
    valid = np.arange(steps)[None, :] < length[:, None]
    lanes = np.concatenate([rec["lane0"][:, None], rec["lane"]], axis=1)
    changes = (lanes[:, 1:] != lanes[:, :-1]) & valid
    n_valid = np.maximum(valid.sum(1), 1)
    return {
        "crashed": rec["crashed"].astype(bool),
        "length": length,
        "lane_changes": changes.sum(1).astype(np.int64),
        "return": np.where(valid, rec["reward"], 0.0).sum(1).astype(np.float64),
        "mean_speed": np.where(valid, rec["speed"], 0.0).sum(1).astype(np.float64) / n_valid,
        "mean_headway": np.where(valid, rec["headway"], 0.0).sum(1).astype(np.float64) / n_valid,
        "speed_steps": rec["speed"][valid].astype(np.float64),
        "headway_steps": rec["headway"][valid].astype(np.float64),
    }


def concat_metrics(parts: list[dict]) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def random_actions(rng: np.random.Generator, n: int, steps: int, env) -> np.ndarray:
    return rng.integers(0, env.num_actions, (n, steps, env.num_agents)).astype(np.int32)


_COMPILED: dict = {}


def compiled(env_id: str, config: dict, x64: bool):
    """(env, params, batched reset, rollout, steps) in float64 (x64) or float32, cached
    per config and precision (call under the matching `jax.enable_x64`)."""
    key = (env_id, json.dumps(config, sort_keys=True), x64)
    if key not in _COMPILED:
        env, params = jaxhighway.make(env_id, config)
        steps = max_steps(params, env)
        reset = jax.jit(
            jax.vmap(env.reset_env, (0, None)), compiler_options=jaxhighway.compiler_options()
        )
        _COMPILED[key] = (env, params, reset, make_rollout(env, steps), steps)
    return _COMPILED[key]


def override(params, values: dict | None):
    """`params` with top-level fields replaced (e.g. {"vehicles_density": 1.5})."""
    if not values:
        return params
    return params.replace(
        **{k: jnp.asarray(v, getattr(params, k).dtype) for k, v in values.items()}
    )


RUNS = ("f32", "f64_paired", "f64")


def run_jax(
    env_id: str,
    config: dict,
    episodes: int,
    batch: int,
    seed: int,
    log=print,
    name: str = "",
    runs: tuple[str, ...] = RUNS,
    overrides: dict | None = None,
) -> tuple[dict[str, dict], dict[str, float]]:
    """The runs (f32, f64-paired, f64; see the module docstring) of `episodes` episodes
    each, in chunks of `batch` envs, with params fields replaced by `overrides`. Returns
    their metrics and wall times."""
    chunks = -(-episodes // batch)
    out: dict[str, list] = {k: [] for k in runs}
    walls = dict.fromkeys(runs, 0.0)
    with jax.enable_x64(False):
        env32, params32, reset32, roll32, steps = compiled(env_id, config, False)
        params32 = override(params32, overrides)
    with jax.enable_x64(True):
        _, params64, reset64, roll64, _ = compiled(env_id, config, True)
        params64 = override(params64, overrides)
    for c in range(chunks):
        n = min(batch, episodes - c * batch)
        actions = random_actions(np.random.default_rng([seed, c]), batch, steps, env32)
        t = time.time()
        with jax.enable_x64(False):
            keys = jax.random.split(jax.random.fold_in(jax.random.key(seed), c), batch)
            _, s32 = reset32(keys, params32)
            if "f32" in runs:
                rec = jax.device_get(roll32(s32, jnp.asarray(actions), params32))
                out["f32"].append(episode_metrics(rec))
            s32 = jax.device_get(s32)
        walls.setdefault("f32", 0.0)
        walls["f32"] += time.time() - t
        if "f64_paired" in runs:
            t = time.time()
            with jax.enable_x64(True):
                s = cast_state(s32, np.float64)
                rec = jax.device_get(roll64(s, jnp.asarray(actions), params64))
            walls["f64_paired"] += time.time() - t
            out["f64_paired"].append(episode_metrics(rec))
        if "f64" in runs:
            t = time.time()
            with jax.enable_x64(True):
                base = jax.random.fold_in(jax.random.key(seed), 1_000_000 + c)
                _, s64 = reset64(jax.random.split(base, batch), params64)
                ind = random_actions(np.random.default_rng([seed, c, 1]), batch, steps, env32)
                rec = jax.device_get(roll64(s64, jnp.asarray(ind), params64))
            walls["f64"] += time.time() - t
            out["f64"].append(episode_metrics(rec))
        if n < batch:
            for k in out:
                out[k][-1] = {m: trim(m, v, out[k][-1], n) for m, v in out[k][-1].items()}
        done = min((c + 1) * batch, episodes)
        log(
            f"  [{name}] {done}/{episodes} episodes; wall "
            + ", ".join(f"{k} {v:.0f} s" for k, v in walls.items())
        )
    return {k: concat_metrics(v) for k, v in out.items()}, walls


def trim(name, values, metrics, n):
    """Keep the first `n` episodes of a chunk (per-step arrays: those episodes' steps)."""
    if name.endswith("_steps"):
        return values[: int(metrics["length"][:n].sum())]
    return values[:n]


# --------------------------------------------------------------------------- highway-env
def run_highway_env(env_id: str, config: dict, seeds: int, seed: int, log=print) -> dict:
    """Real highway-env episodes (seeds 0..seeds-1) with random actions; also jaxhighway
    f32 and f64 from `reset_from_highway_seed` with the same actions (paired)."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the envs)

    hw = gym.make(env_id, config=dict(config))
    u = hw.unwrapped
    with jax.enable_x64(False):
        env32, _, _, _, steps = compiled(env_id, config, False)
    actions = random_actions(np.random.default_rng([seed, 7]), seeds, steps, env32)
    multi = env32.env_config.multi_agent_action
    rec = {k: np.zeros((seeds, steps)) for k in ("speed", "headway", "reward")}
    rec["lane"] = np.zeros((seeds, steps), np.int64)
    rec.update(length=np.zeros(seeds, np.int64), crashed=np.zeros(seeds, bool))
    rec["lane0"] = np.zeros(seeds, np.int64)
    start = time.time()
    for s in range(seeds):
        hw.reset(seed=s)
        ego = u.controlled_vehicles[0]
        rec["lane0"][s] = ego.lane_index[2]
        for t in range(steps):
            a = tuple(int(x) for x in actions[s, t]) if multi else int(actions[s, t, 0])
            _, r, te, tr, _ = hw.step(a)
            x = np.array([v.position[0] for v in u.road.vehicles])
            lane = np.array([v.lane_index[2] for v in u.road.vehicles])
            k = u.road.vehicles.index(ego)
            dx = x - x[k]
            ahead = (lane == lane[k]) & (dx > 0)
            ahead[k] = False
            rec["speed"][s, t] = ego.speed
            rec["headway"][s, t] = min(dx[ahead].min() if ahead.any() else np.inf, HEADWAY_CAP)
            rec["lane"][s, t] = lane[k]
            rec["reward"][s, t] = r
            if te or tr:
                rec["length"][s], rec["crashed"][s] = t + 1, bool(te)
                break
        if (s + 1) % 50 == 0 or s + 1 == seeds:
            log(f"  [highway-env {env_id}] {s + 1}/{seeds} episodes, {time.time() - start:.0f} s")
    hw.close()
    wall = time.time() - start
    out = {"highway_env": episode_metrics(rec)}
    for tag, x64 in (("f32_seeded", False), ("f64_seeded", True)):
        with jax.enable_x64(x64):
            env, params, _, roll, _ = compiled(env_id, config, x64)
            states = [jaxhighway.reset_from_highway_seed(env, params, s)[1] for s in range(seeds)]
            state = jax.tree.map(lambda *xs: jnp.stack(xs), *states)
            r = jax.device_get(roll(state, jnp.asarray(actions), params))
        out[tag] = episode_metrics(r)
    return out, wall


# --------------------------------------------------------------------------- tests
def independent_tests(a: dict, b: dict, reps: int = 2000) -> dict:
    """Two-sample tests of run a (float32) against an independent run b."""
    res = {"crashed": proportion_test(a["crashed"], b["crashed"])}
    for k in ("length", "lane_changes"):
        top = int(max(a[k].max(), b[k].max()))
        res[k] = {
            "mean_a": _f(a[k].mean()),
            "mean_b": _f(b[k].mean()),
            **mean_diff(a[k], b[k]),
            "p_ks": _f(stats.ks_2samp(a[k], b[k]).pvalue),
            "p_mannwhitney": _f(stats.mannwhitneyu(a[k], b[k]).pvalue),
            "chi2": chi2_homogeneity(counts_of(a[k], top), counts_of(b[k], top)),
        }
    for k in ("mean_speed", "mean_headway", "return"):
        res[k] = {
            "mean_a": _f(a[k].mean()),
            "mean_b": _f(b[k].mean()),
            **mean_diff(a[k], b[k]),
            "p_ks": _f(stats.ks_2samp(a[k], b[k]).pvalue),
        }
    for k, bins in (("speed_steps", SPEED_BINS), ("headway_steps", HEADWAY_BINS)):
        ha = episode_histograms(a[k], a["length"], bins)
        hb = episode_histograms(b[k], b["length"], bins)
        res[k] = {
            "n_a": int(a[k].size),
            "n_b": int(b[k].size),
            "mean_a": _f(a[k].mean()),
            "mean_b": _f(b[k].mean()),
            "chi2_descriptive": chi2_homogeneity(ha.sum(0), hb.sum(0)),
            "chi2_permutation": permutation_chi2(ha, hb, reps),
        }
    return res


def paired_tests(a: dict, b: dict) -> dict:
    """Episode-by-episode comparison of runs a and b (same initial states and actions)."""
    ca, cb = a["crashed"], b["crashed"]
    only_a, only_b = int((ca & ~cb).sum()), int((~ca & cb).sum())
    mcnemar = stats.binomtest(only_a, only_a + only_b, 0.5).pvalue if only_a + only_b else 1.0
    d = ca.astype(np.float64) - cb.astype(np.float64)
    se = d.std(ddof=1) / math.sqrt(d.size)
    same = {k: a[k] == b[k] for k in ("crashed", "length", "lane_changes")}
    res = {
        "n": int(ca.size),
        "same_crashed": _f(same["crashed"].mean()),
        "same_length": _f(same["length"].mean()),
        "same_lane_changes": _f(same["lane_changes"].mean()),
        "same_all": _f((same["crashed"] & same["length"] & same["lane_changes"]).mean()),
        "crashed": {
            "only_a": only_a,
            "only_b": only_b,
            "diff": _f(d.mean()),
            "ci95": [_f(d.mean() - 1.96 * se), _f(d.mean() + 1.96 * se)],
            "p_mcnemar_exact": _f(mcnemar),
        },
    }
    for k in ("length", "lane_changes", "mean_speed", "mean_headway", "return"):
        d = np.asarray(a[k], np.float64) - np.asarray(b[k], np.float64)
        se = d.std(ddof=1) / math.sqrt(d.size)
        p = stats.wilcoxon(d).pvalue if np.any(d != 0) else 1.0
        res[k] = {
            "diff": _f(d.mean()),
            "ci95": [_f(d.mean() - 1.96 * se), _f(d.mean() + 1.96 * se)],
            "max_abs_diff": _f(np.abs(d).max()),
            "p_wilcoxon": _f(p),
        }
    return res


PAIRED_DISCRETE = ("crashed", "length", "lane_changes")


def summary(m: dict) -> dict:
    return {
        "episodes": int(m["crashed"].size),
        "crash_rate": _f(m["crashed"].mean()),
        "mean_length": _f(m["length"].mean()),
        "mean_lane_changes": _f(m["lane_changes"].mean()),
        "mean_return": _f(m["return"].mean()),
        "mean_speed": _f(m["speed_steps"].mean()),
        "mean_headway": _f(m["headway_steps"].mean()),
        "steps": int(m["length"].sum()),
    }


def min_p(tests: dict) -> float:
    """The smallest inferential p-value of a test dict (the naive per-step chi-square,
    which is descriptive, excluded)."""
    ps = []

    def walk(d, path):
        for k, v in d.items():
            if isinstance(v, dict):
                if k != "chi2_descriptive":
                    walk(v, path + (k,))
            elif k.startswith("p") and isinstance(v, float):
                ps.append(v)

    walk(tests, ())
    return min(ps) if ps else 1.0


# --------------------------------------------------------------------------- report
def run(configs, episodes, batch, seed, highway_env=None, log=print) -> dict:
    """Run every config (and real highway-env for {config: episodes} in `highway_env`);
    returns the result dict (and the raw metrics under "_metrics")."""
    start = time.time()
    result = {"configs": {}, "highway_env": {}, "_metrics": {}}
    for name in configs:
        env_id, config = CONFIGS[name]
        log(f"{name}: {env_id} {config}")
        m, walls = run_jax(env_id, config, episodes, min(batch, episodes), seed, log, name)
        result["_metrics"][name] = m
        ind = independent_tests(m["f32"], m["f64"])
        par = paired_tests(m["f32"], m["f64_paired"])
        result["configs"][name] = {
            "env_id": env_id,
            "config": config,
            "wall_s": {k: round(v, 1) for k, v in walls.items()},
            "summary": {k: summary(v) for k, v in m.items()},
            "independent": ind,
            "paired": par,
            "min_p_independent": min_p(ind),
            "min_p_paired": min_p({k: par[k] for k in PAIRED_DISCRETE}),
        }
        log(
            f"  [{name}] smallest p: two-sample {min_p(ind):.3g}, paired "
            f"{result['configs'][name]['min_p_paired']:.3g}"
        )
    for name, n in (highway_env or {}).items():
        env_id, config = CONFIGS[name]
        hm, wall = run_highway_env(env_id, config, n, seed, log)
        result["_metrics"]["highway_env:" + name] = hm
        ours = result["_metrics"][name]["f32"] if name in result["_metrics"] else None
        r = {
            "episodes": n,
            "wall_s": round(wall, 1),
            "summary": {k: summary(v) for k, v in hm.items()},
            "paired_f32": paired_tests(hm["f32_seeded"], hm["highway_env"]),
            "paired_f64": paired_tests(hm["f64_seeded"], hm["highway_env"]),
        }
        if ours is not None:
            r["independent_f32"] = independent_tests(ours, hm["highway_env"])
            r["min_p_independent"] = min_p(r["independent_f32"])
        result["highway_env"][name] = r
    result["meta"] = {
        "episodes": episodes,
        "batch": batch,
        "seed": seed,
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "wall_s": round(time.time() - start, 1),
    }
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m parity.statistics", description=__doc__.split("\n")[0]
    )
    p.add_argument("--configs", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    p.add_argument("--episodes", type=int, default=10000, help="episodes per config and run")
    p.add_argument("--batch", type=int, default=1024, help="envs per vmapped chunk")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--highway-env",
        nargs="*",
        default=[],
        metavar="CONFIG:EPISODES",
        help="also run real highway-env, e.g. highway-fast-v0:300 (seeds 0..EPISODES-1)",
    )
    p.add_argument("--out", default="parity/results", help="directory for JSON and Markdown")
    args = p.parse_args(argv)

    def log(msg):
        print(msg, flush=True)

    hw = {}
    for item in args.highway_env:
        name, _, n = item.partition(":")
        if name not in CONFIGS or not n.isdigit():
            p.error(f"--highway-env takes CONFIG:EPISODES with CONFIG in {list(CONFIGS)}")
        hw[name] = int(n)
    result = run(args.configs, args.episodes, args.batch, args.seed, hw, log)
    result.pop("_metrics")
    result["meta"]["command"] = command_line("parity.statistics", argv)
    write_results(args.out, "float32_stats", result, to_markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
