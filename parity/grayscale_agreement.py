"""`python -m parity.grayscale_agreement`: jaxhighway's GrayscaleObservation frames against
highway-env's, pixel by pixel, on the same states.

For each seed, highway-env runs an episode with random actions; after its reset and each
step, highway-env's state is read into jaxhighway (`parity.from_highway_env`) and
jaxhighway renders the newest frame of it (`GrayscaleEnv.frame`), compared with the
newest frame of highway-env's own stack. Prints and writes (JSON, Markdown) per config:
frames, frames identical, pixels that differ (count and share), the largest gray-level
difference. Examples:

    python -m parity.grayscale_agreement --seeds 20
    python -m parity.grayscale_agreement --env-ids highway-fast-v0 merge-v0 --float32

Runs in float64 unless --float32.
"""

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

import jaxhighway
from jaxhighway.observation_config import GRAYSCALE_EXAMPLE as GRAYSCALE

DEFAULT_IDS = ("highway-v0", "highway-fast-v0", "merge-v0", "roundabout-v0", "u-turn-v0")


def compare_episode(env_id: str, seed: int, config: dict, max_steps: int) -> dict:
    """Per-frame pixel differences over one random-action episode."""
    import gymnasium as gym
    import highway_env  # noqa: F401

    from parity.lockstep import make_policy
    from parity.state_translate import from_highway_env

    hw = gym.make(env_id, config=config)
    obs_hw, _ = hw.reset(seed=seed)
    env, params, _ = from_highway_env(hw)
    frame = jax.jit(env.frame)
    c = env.env_config
    act = make_policy("random", env.num_agents, c.multi_agent_action, c.num_actions)
    rng = np.random.default_rng(seed)
    frames = identical = differing = pixels = 0
    worst = 0
    for t in range(max_steps + 1):
        _, _, state = from_highway_env(hw)
        ours = np.asarray(frame(state, params))
        theirs = np.asarray(obs_hw)[..., -1, :, :]
        diff = np.abs(ours.astype(np.int32) - theirs.astype(np.int32))
        frames += 1
        identical += int(not diff.any())
        differing += int(np.count_nonzero(diff))
        pixels += diff.size
        worst = max(worst, int(diff.max()))
        if t == max_steps:
            break
        obs_hw, _, terminated, truncated, _ = hw.step(act(t, rng))
        if terminated or truncated:
            break
    hw.close()
    return {"frames": frames, "identical": identical, "differing": differing,
            "pixels": pixels, "max_diff": worst}  # fmt: skip


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-ids", nargs="+", default=list(DEFAULT_IDS),
                        choices=list(jaxhighway.ENV_IDS))  # fmt: skip
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--max-steps", type=int, default=40, help="steps per episode at most")
    parser.add_argument("--float32", action="store_true", help="jaxhighway in float32")
    parser.add_argument("--out", default=None, help="write <out>.json and <out>.md")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.max_steps < 0:
        parser.error("--seeds must be >= 1 and --max-steps >= 0")
    # Before any array exists (the tests import this module: no global switch there).
    jax.config.update("jax_enable_x64", not args.float32)
    rows = []
    for env_id in args.env_ids:
        start = time.time()
        total = {"frames": 0, "identical": 0, "differing": 0, "pixels": 0, "max_diff": 0}
        for seed in range(args.seeds):
            r = compare_episode(env_id, seed, {"observation": GRAYSCALE}, args.max_steps)
            for k in ("frames", "identical", "differing", "pixels"):
                total[k] += r[k]
            total["max_diff"] = max(total["max_diff"], r["max_diff"])
            print(f"  [{env_id}] seed {seed}: {r['identical']}/{r['frames']} frames identical, "
                  f"{r['differing']} pixels differ", flush=True)  # fmt: skip
        rows.append({"env_id": env_id, "dtype": "float32" if args.float32 else "float64",
                     "seeds": args.seeds, **total,
                     "differing_share": total["differing"] / total["pixels"],
                     "wall_s": round(time.time() - start, 1)})  # fmt: skip
    header = ("| env id | dtype | seeds | frames | identical frames | differing pixels | "
              "share | max gray diff |\n|---|---|---:|---:|---:|---:|---:|---:|")  # fmt: skip
    lines = [header] + [
        f"| {r['env_id']} | {r['dtype']} | {r['seeds']} | {r['frames']} | {r['identical']} | "
        f"{r['differing']} | {r['differing_share']:.2e} | {r['max_diff']} |"
        for r in rows
    ]
    print("\n".join(lines))
    if args.out:
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        with open(args.out + ".json", "w") as f:
            json.dump(rows, f, indent=1)
        with open(args.out + ".md", "w") as f:
            f.write(f"`python -m parity.grayscale_agreement {' '.join(argv or sys.argv[1:])}`\n\n")
            f.write("\n".join(lines) + "\n")
    return rows


if __name__ == "__main__":
    main()
