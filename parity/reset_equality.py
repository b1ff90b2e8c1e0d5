"""`python -m parity.reset_equality`: `jaxhighway.reset_from_highway_seed` against
highway-env's own `reset(seed=seed)`, seed by seed: every leaf of the state (positions,
headings, speeds, lanes, targets, timers, exponents, routes, ...) and the observation.

    python -m parity.reset_equality --seeds 200 --bit-exact
    python -m parity.reset_equality --env-ids roundabout-v0 exit-v0 --seeds 50
    python -m parity.reset_equality --env-ids merge-generic-v0 --config '{"vehicles_count": 12}'

Runs in float64; with --bit-exact jaxhighway rounds as NumPy (`bit_exact=True`), where
every seed should be bit-equal. Prints a table and writes it as JSON and Markdown.
"""

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

from jaxhighway.numerics import BIT_EXACT_XLA_FLAG

BIT_EXACT = "--bit-exact" in sys.argv[1:]
if BIT_EXACT:  # read by XLA when the backend starts
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " " + BIT_EXACT_XLA_FLAG
jax.config.update("jax_enable_x64", True)

import jaxhighway  # noqa: E402

DEFAULT_IDS = ("highway-v0", "merge-v0", "roundabout-v0", "exit-v0", "two-way-v0", "u-turn-v0")


def compare_reset(
    env_id: str, seed: int, bit_exact: bool, config: dict | None = None
) -> tuple[bool, float]:
    """(bit-equal, max abs difference) of jaxhighway's seeded reset and highway-env's."""
    import gymnasium as gym
    import highway_env  # noqa: F401

    from parity.state_translate import from_highway_env

    hw = gym.make(env_id, config=config or {})
    obs_hw, _ = hw.reset(seed=seed)
    env, params, want = from_highway_env(hw, bit_exact=bit_exact)
    obs, state = jaxhighway.reset_from_highway_seed(env, params, seed)
    pairs = list(zip(jax.tree.leaves(state), jax.tree.leaves(want), strict=True))
    pairs.append((obs, obs_hw))
    equal, worst = True, 0.0
    for a, b in pairs:
        a, b = np.asarray(a), np.asarray(b)
        equal &= bool(np.array_equal(a, b))
        if a.size:
            worst = max(worst, float(np.max(np.abs(a.astype(float) - b.astype(float)))))
    hw.close()
    return equal, worst


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-ids", nargs="+", default=list(DEFAULT_IDS),
                        choices=list(jaxhighway.ENV_IDS))  # fmt: skip
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--seed0", type=int, default=0)
    parser.add_argument("--bit-exact", action="store_true")
    parser.add_argument("--config", type=json.loads, default=None,
                        help="a highway-env config dict (JSON) for every id")  # fmt: skip
    parser.add_argument("--out", default=None, help="write <out>.json and <out>.md")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    rows = []
    for env_id in args.env_ids:
        start, equal, worst = time.time(), 0, 0.0
        for seed in range(args.seed0, args.seed0 + args.seeds):
            same, diff = compare_reset(env_id, seed, args.bit_exact, args.config)
            equal += same
            worst = max(worst, diff)
        rows.append({"env_id": env_id, "config": args.config or {},
                     "bit_exact": args.bit_exact, "seeds": args.seeds,
                     "bit_equal_seeds": equal, "max_abs_difference": worst,
                     "wall_s": round(time.time() - start, 1)})  # fmt: skip
        print(f"{env_id}: {equal}/{args.seeds} seeds bit-equal, max |difference| {worst:.1e}",
              flush=True)  # fmt: skip
    table = ["| env id | config | mode | seeds | bit-equal seeds | max abs difference |",
             "|---|---|---|---:|---:|---:|"]  # fmt: skip
    for r in rows:
        mode = "bit-exact" if r["bit_exact"] else "default float64"
        table.append(f"| {r['env_id']} | {json.dumps(r['config']) if r['config'] else 'default'} "
                     f"| {mode} | {r['seeds']} | {r['bit_equal_seeds']} | "
                     f"{r['max_abs_difference']:.1e} |")  # fmt: skip
    print("\n".join(table))
    if args.out:
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        with open(args.out + ".json", "w") as f:
            json.dump(rows, f, indent=2)
        with open(args.out + ".md", "w") as f:
            f.write("\n".join(table) + "\n")
    return rows


if __name__ == "__main__":
    main()
