"""`python -m parity.reset_statistics`: the `jax.random` reset against highway-env's own resets.

Per config, N resets of `env.reset(key, params)` in float32 and in float64 (keys from
`--seed` + 1000 x the config's position) are compared with
M resets of real highway-env (`gym.make(env_id, config).reset(seed=s)`, s = 0..M-1), by
two-sample tests: Kolmogorov-Smirnov for continuous statistics, chi-square homogeneity for
lanes. Statistics (slots in `road.vehicles` order; controlled vehicles interleaved):

* ego x (controlled vehicle 0), ego lane; x gap before each later controlled vehicle; lanes
  of all controlled vehicles;
* traffic gaps: x of each traffic vehicle minus x of the slot before it (pooled; gaps are
  independent draws); the first gap (ego to the first traffic vehicle) separately;
* traffic speed, traffic lane, traffic DELTA (pooled; i.i.d. per vehicle);
* IDM timer (pooled; a deterministic function (x + y) pi mod 1 of the position, so
  correlated within a reset: descriptive) and the timer of the first traffic vehicle;
* x of the last vehicle (the extent of the spawned traffic);
* the ego's initial headway (nearest vehicle ahead on its lane, capped at 200 m).

A power row checks that the tests see a small shift: the float32 reset with
`vehicles_density` x `--shift` (default 1.05: gaps 5% shorter) against the same highway-env
resets, for the first config.

    python -m parity.reset_statistics --resets 10000 --seeds 3000

writes parity/results/reset_stats.{json,md}.
"""

import argparse
import json
import sys
import time

import jax
import numpy as np
from scipy import stats

import jaxhighway
from parity.stat_report import command_line, write_results
from parity.stat_tests import chi2_homogeneity
from parity.statistics import HEADWAY_CAP

CONFIGS = {
    "highway-v0": ("highway-v0", {}),
    "highway-fast-v0": ("highway-fast-v0", {}),
    "multi-agent": ("highway-v0", jaxhighway.multi_agent_config(3, 10)),
    "3-lanes-dense": (
        "highway-v0",
        {"lanes_count": 3, "vehicles_density": 1.5, "initial_lane_id": 1, "ego_spacing": 1.5},
    ),
}
CONTINUOUS = (
    "ego_x",
    "controlled_gap",
    "first_gap",
    "traffic_gap",
    "traffic_speed",
    "traffic_delta",
    "traffic_timer",
    "first_timer",
    "last_x",
    "ego_headway",
)
CATEGORICAL = ("ego_lane", "controlled_lane", "traffic_lane")
DESCRIPTIVE = ("traffic_timer",)


def reset_samples(x, lane, speed, delta, timer, is_controlled) -> dict[str, np.ndarray]:
    """Statistics of a batch of resets: arrays (resets, vehicles) in slot order."""
    x, lane = np.asarray(x, np.float64), np.asarray(lane, np.int64)
    is_c = np.asarray(is_controlled, bool)
    traffic = ~is_c
    gaps = np.diff(x, axis=1)
    ctrl = np.flatnonzero(is_c)
    dx = x - x[:, :1]
    ahead = (lane == lane[:, :1]) & (dx > 0)
    headway = np.min(np.where(ahead, dx, np.inf), axis=1)
    out = {
        "ego_x": x[:, 0],
        "controlled_gap": gaps[:, ctrl[1:] - 1].ravel(),
        "first_gap": gaps[:, 0],
        "traffic_gap": gaps[:, traffic[1:]].ravel(),
        "traffic_speed": np.asarray(speed, np.float64)[:, traffic].ravel(),
        "traffic_delta": np.asarray(delta, np.float64)[:, traffic].ravel(),
        "traffic_timer": np.asarray(timer, np.float64)[:, traffic].ravel(),
        "first_timer": np.asarray(timer, np.float64)[:, 1],
        "last_x": x[:, -1],
        "ego_headway": np.minimum(headway, HEADWAY_CAP),
        "ego_lane": lane[:, 0],
        "controlled_lane": lane[:, is_c].ravel(),
        "traffic_lane": lane[:, traffic].ravel(),
    }
    return out


def jax_resets(env_id: str, config: dict, n: int, seed: int, x64: bool, overrides=None):
    """Statistics of `n` `jax.random` resets (float64 with `x64`)."""
    with jax.enable_x64(x64):
        env, params = jaxhighway.make(env_id, config)
        if overrides:
            params = params.replace(
                **{k: jax.numpy.asarray(v, getattr(params, k).dtype) for k, v in overrides.items()}
            )
        reset = jax.jit(jax.vmap(env.reset_env, (0, None)))
        keys = jax.random.split(jax.random.key(seed), n)
        v = jax.device_get(reset(keys, params)[1].vehicles)
    return reset_samples(
        v.position[..., 0], v.lane_index, v.speed, v.delta, v.timer, v.is_controlled[0]
    )


def highway_env_resets(env_id: str, config: dict, seeds: int, seed0: int = 0, log=print):
    """Statistics of real highway-env resets with seeds seed0 .. seed0 + seeds - 1."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the envs)

    hw = gym.make(env_id, config=dict(config))
    u = hw.unwrapped
    rows = {k: [] for k in ("x", "lane", "speed", "delta", "timer")}
    start = time.time()
    for i, s in enumerate(range(seed0, seed0 + seeds)):
        hw.reset(seed=s)
        vs = u.road.vehicles
        controlled = {id(c) for c in u.controlled_vehicles}
        is_c = np.array([id(v) in controlled for v in vs])
        rows["x"].append([v.position[0] for v in vs])
        rows["lane"].append([v.lane_index[2] for v in vs])
        rows["speed"].append([v.speed for v in vs])
        rows["delta"].append([0.0 if c else v.DELTA for v, c in zip(vs, is_c, strict=True)])
        rows["timer"].append([0.0 if c else v.timer for v, c in zip(vs, is_c, strict=True)])
        if (i + 1) % 500 == 0 or i + 1 == seeds:
            log(f"  [highway-env {env_id}] {i + 1}/{seeds} resets, {time.time() - start:.0f} s")
    hw.close()
    return reset_samples(*(np.array(rows[k]) for k in rows), is_c), time.time() - start


def compare(a: dict, b: dict) -> dict:
    """Two-sample tests of every statistic of reset samples a and b."""
    out = {}
    for k in CONTINUOUS:
        if a[k].size == 0 or b[k].size == 0:
            continue
        ks = stats.ks_2samp(a[k], b[k])
        out[k] = {
            "test": "KS",
            "n_a": int(a[k].size),
            "n_b": int(b[k].size),
            "mean_a": float(a[k].mean()),
            "mean_b": float(b[k].mean()),
            "statistic": float(ks.statistic),
            "p": float(ks.pvalue),
            "descriptive": k in DESCRIPTIVE,
        }
    for k in CATEGORICAL:
        top = int(max(a[k].max(), b[k].max()))
        ca, cb = np.bincount(a[k], minlength=top + 1), np.bincount(b[k], minlength=top + 1)
        if (ca > 0).sum() <= 1 and (cb > 0).sum() <= 1:
            same = bool(np.array_equal(ca > 0, cb > 0))
            out[k] = {
                "test": "constant",
                "value_a": int(np.argmax(ca)),
                "value_b": int(np.argmax(cb)),
                "p": 1.0 if same else 0.0,
            }
            continue
        chi = chi2_homogeneity(ca, cb)
        out[k] = {
            "test": "chi2",
            "counts_a": ca.tolist(),
            "counts_b": cb.tolist(),
            "statistic": chi["chi2"],
            "dof": chi["dof"],
            "p": chi["p"],
        }
    return out


def min_p(tests: dict) -> float:
    return min(t["p"] for t in tests.values() if not t.get("descriptive"))


def run(configs, resets, seeds, seed, shift=1.05, log=print) -> dict:
    start = time.time()
    result = {"configs": {}}
    for i, name in enumerate(configs):
        env_id, config = CONFIGS[name]
        log(f"{name}: {env_id} {config}")
        hw, wall = highway_env_resets(env_id, config, seeds, log=log)
        r = {"env_id": env_id, "config": config, "highway_env_wall_s": round(wall, 1)}
        for tag, x64 in (("f32", False), ("f64", True)):
            ours = jax_resets(env_id, config, resets, seed + 1000 * i, x64)
            r[tag] = compare(ours, hw)
            r[f"min_p_{tag}"] = min_p(r[tag])
            log(f"  [{name}] {tag}: smallest p {r[f'min_p_{tag}']:.3g}")
        if i == 0 and shift:
            density = shift * float(jaxhighway.make(env_id, config)[1].vehicles_density)
            ours = jax_resets(
                env_id, config, resets, seed + 1000 * i + 1, False, {"vehicles_density": density}
            )
            r["power"] = {"vehicles_density": density, "tests": compare(ours, hw)}
            r["power"]["min_p"] = min_p(r["power"]["tests"])
            log(f"  [{name}] power (density x{shift}): smallest p {r['power']['min_p']:.3g}")
        result["configs"][name] = r
    result["meta"] = {
        "resets": resets,
        "seeds": seeds,
        "seed": seed,
        "shift": shift,
        "jax": jax.__version__,
        "wall_s": round(time.time() - start, 1),
    }
    return result


LABELS = {
    "ego_x": "ego x [m]",
    "controlled_gap": "gap before controlled k>0 [m]",
    "first_gap": "first gap (ego to slot 1) [m]",
    "traffic_gap": "traffic gaps [m]",
    "traffic_speed": "traffic speed [m/s]",
    "traffic_delta": "traffic DELTA",
    "traffic_timer": "traffic timer (descriptive)",
    "first_timer": "timer of slot 1",
    "last_x": "last vehicle x [m]",
    "ego_headway": "ego initial headway [m]",
    "ego_lane": "ego lane",
    "controlled_lane": "controlled lanes",
    "traffic_lane": "traffic lanes",
}


def _cell(t: dict) -> str:
    if t["test"] == "constant":
        return f"const {t['value_a']} / {t['value_b']}"
    if t["test"] == "chi2":
        return f"chi2 p={t['p']:.3g}"
    return f"p={t['p']:.3g} (D={t['statistic']:.3f})"


def to_markdown(result: dict) -> str:
    meta = result["meta"]
    names = list(result["configs"])
    lines = [
        "# Reset distribution: `jax.random` reset vs highway-env",
        "",
        f"`{meta.get('command', '')}`: {meta['resets']} jaxhighway resets per precision vs "
        f"{meta['seeds']} real highway-env resets (seeds 0..{meta['seeds'] - 1}) per config; "
        f"two-sample KS (continuous: p and statistic D) and chi-square (lanes); jax "
        f"{meta['jax']}, wall {meta['wall_s']:.0f} s. Configs: "
        + "; ".join(f"{n} = {result['configs'][n]['env_id']} {_cfg(result, n)}" for n in names)
        + ".",
        "",
        "| statistic | " + " | ".join(f"{n} f32 | {n} f64" for n in names) + " |",
        "|---|" + "---|" * (2 * len(names)),
    ]
    for k in (*CONTINUOUS, *CATEGORICAL):
        cells = []
        for n in names:
            r = result["configs"][n]
            for tag in ("f32", "f64"):
                cells.append(_cell(r[tag][k]) if k in r[tag] else "-")
        lines.append(f"| {LABELS[k]} | " + " | ".join(cells) + " |")
    lines.append(
        "| **smallest p** | "
        + " | ".join(
            f"**{result['configs'][n]['min_p_f32']:.3g}** | "
            f"**{result['configs'][n]['min_p_f64']:.3g}**"
            for n in names
        )
        + " |"
    )
    for n in names:
        pw = result["configs"][n].get("power")
        if pw:
            t = pw["tests"]
            lines += [
                "",
                f"Power check ({n}): float32 reset with vehicles_density = "
                f"{pw['vehicles_density']:g} vs highway-env's default: traffic gaps "
                f"{_cell(t['traffic_gap'])}, last vehicle x {_cell(t['last_x'])}, "
                f"ego headway {_cell(t['ego_headway'])}; smallest p {pw['min_p']:.3g}.",
            ]
    return "\n".join(lines) + "\n"


def _cfg(result, name) -> str:
    c = result["configs"][name]["config"]
    if name == "multi-agent":
        return "3 controlled + 10 traffic (`multi_agent_config(3, 10)`)"
    return json.dumps(c) if c else "defaults"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m parity.reset_statistics", description=__doc__.split("\n")[0]
    )
    p.add_argument("--configs", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    p.add_argument("--resets", type=int, default=10000, help="jax.random resets per precision")
    p.add_argument("--seeds", type=int, default=3000, help="highway-env resets per config")
    p.add_argument("--seed", type=int, default=0, help="jax.random seed")
    p.add_argument("--shift", type=float, default=1.05, help="density factor of the power row")
    p.add_argument("--out", default="parity/results", help="directory for JSON and Markdown")
    args = p.parse_args(argv)

    def log(msg):
        print(msg, flush=True)

    result = run(args.configs, args.resets, args.seeds, args.seed, args.shift, log)
    result["meta"]["command"] = command_line("parity.reset_statistics", argv)
    write_results(args.out, "reset_stats", result, to_markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
