"""Rendering speed of `jaxhighway.render` and of episode-to-GIF, with highway-env's pygame
renderer as the peer.

Measured (highway-v0 defaults: 600 x 150 px, scaling 5.5, 51 vehicles):
- one frame: jitted `render` of one state, per call;
- batched frames: `jit(vmap(render))` over B env states, frames/s = B / wall;
- a trajectory: `video.render_frames` over 41 stacked states (one episode);
- episode to GIF: `video.rollout_gif` of a 40-step highway-v0 episode (IDLE policy, the
  first seed whose episode lasts the full 40 steps), one frame per step (41 frames at
  2 fps, highway-env's rate) and every simulation frame (601 frames at 30 fps); the rollout
  + rendering (one jitted scan) and the GIF encoding are timed apart;
- highway-env 1.12.1: `env.render()` (rgb_array, pygame, offscreen) per frame.

Compile times (AOT `lower().compile()`, or the first call) are reported apart from the
timed runs; every timed figure is the median of `--repeats` runs.

    python bench/render_bench.py --out bench/results/render
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import jaxhighway  # noqa: E402
from jaxhighway import video  # noqa: E402
from jaxhighway.render import render  # noqa: E402


def timed(fn, repeats):
    """(median, min, max) wall seconds of `fn()` (blocked on its result)."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), min(walls), max(walls)


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def batched_states(env, params, n, seed=0):
    keys = jax.random.split(jax.random.key(seed), n)
    return jax.jit(jax.vmap(env.reset_env, in_axes=(0, None)))(keys, params)[1]


def bench_frames(env, params, batches, repeats):
    rows = []
    _, state = env.reset(jax.random.key(0), params)
    t0 = time.perf_counter()
    one = jax.jit(lambda s: render(s, env)).lower(state).compile()
    compile_s = time.perf_counter() - t0
    med, lo, hi = timed(lambda: one(state), max(repeats, 20))
    rows.append({"case": "one frame", "batch": 1, "compile_s": compile_s, "wall_s": med,
                 "min_s": lo, "max_s": hi, "frames_per_s": 1 / med})  # fmt: skip
    for b in batches:
        states = batched_states(env, params, b)
        t0 = time.perf_counter()
        fn = jax.jit(jax.vmap(lambda s: render(s, env))).lower(states).compile()
        compile_s = time.perf_counter() - t0
        med, lo, hi = timed(lambda fn=fn, states=states: fn(states), repeats)
        rows.append({"case": "vmap batch", "batch": b, "compile_s": compile_s, "wall_s": med,
                     "min_s": lo, "max_s": hi, "frames_per_s": b / med})  # fmt: skip
    # One episode's trajectory (time axis), through video.render_frames.
    states = batched_states(env, params, 41, seed=1)
    t0 = time.perf_counter()
    jax.block_until_ready(video.render_frames(states, env))
    compile_s = time.perf_counter() - t0
    med, lo, hi = timed(lambda: video.render_frames(states, env), repeats)
    rows.append({"case": "render_frames (41, ...)", "batch": 41, "compile_s": compile_s,
                 "wall_s": med, "min_s": lo, "max_s": hi, "frames_per_s": 41 / med})  # fmt: skip
    return rows


def idle(key, obs):
    return jnp.int32(1)


def bench_gif(env, params, repeats, tmp):
    # The first seed whose IDLE episode lasts the full 40 steps (compiles the rollout).
    t0 = time.perf_counter()
    video.rollout_frames(env, params, idle, jax.random.key(0))
    compile_s = time.perf_counter() - t0
    seed = next(
        s for s in range(50)
        if video.rollout_frames(env, params, idle, jax.random.key(s))[1]["steps"] == 40
    )  # fmt: skip
    rows = []
    for every_frame, reps in ((False, repeats), (True, max(repeats // 2, 2))):
        key = jax.random.key(seed)
        path = Path(tmp) / f"episode_{int(every_frame)}.gif"
        t0 = time.perf_counter()
        video.rollout_gif(env, params, idle, key, path, every_frame=every_frame)
        first_s = time.perf_counter() - t0
        if not every_frame:
            first_s += compile_s  # compiled above, for the seed search
        totals, rollouts, encodes = [], [], []
        for _ in range(reps):
            t0 = time.perf_counter()
            frames, info = video.rollout_frames(env, params, idle, key, every_frame=every_frame)
            t1 = time.perf_counter()
            video.write_video(path, frames, info["fps"])
            t2 = time.perf_counter()
            totals.append(t2 - t0)
            rollouts.append(t1 - t0)
            encodes.append(t2 - t1)
        rows.append({
            "every_frame": every_frame, "seed": seed, "steps": info["steps"],
            "frames": info["frames"], "fps": info["fps"], "gif_bytes": path.stat().st_size,
            "first_call_s": first_s, "total_s": statistics.median(totals),
            "total_min_s": min(totals), "rollout_render_s": statistics.median(rollouts),
            "encode_s": statistics.median(encodes),
        })  # fmt: skip
    return rows


def bench_highway_env(frames):
    import gymnasium as gym
    import highway_env  # noqa: F401

    hw = gym.make("highway-v0", render_mode="rgb_array")
    hw.reset(seed=0)
    hw.render()
    walls = []
    for t in range(frames):
        if t % 10 == 9:
            hw.step(1)
        t0 = time.perf_counter()
        hw.render()
        walls.append(time.perf_counter() - t0)
    hw.close()
    med = statistics.median(walls)
    return {"case": "highway-env env.render() (pygame)", "batch": 1, "wall_s": med,
            "min_s": min(walls), "max_s": max(walls), "frames_per_s": 1 / med}  # fmt: skip


def to_markdown(result) -> str:
    m = result["machine"]
    lines = [
        "# jaxhighway rendering speed",
        "",
        f"- CPU: {m['cpu']}, {m['cores']} usable cores; jax {m['jax']}, backend "
        f"`{m['backend']}`, python {m['python']}",
        f"- load average at start {m['load_start']}, at end {m['load_end']}",
        f"- highway-v0 defaults: {m['frame']}, {m['vehicles']} vehicles; timed figures are "
        f"medians of {result['repeats']} runs, compile times apart",
        "",
        "## Frames",
        "",
        "| case | batch | frames/s | wall s (median) | min | max | compile s |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in result["frames"]:
        compile_s = f"{r['compile_s']:.2f}" if "compile_s" in r else "-"
        lines.append(
            f"| {r['case']} | {r['batch']} | {r['frames_per_s']:,.0f} | {r['wall_s']:.4f} | "
            f"{r['min_s']:.4f} | {r['max_s']:.4f} | {compile_s} |"
        )
    lines += [
        "",
        "## 40-step highway-v0 episode to GIF (IDLE policy, `video.rollout_gif`)",
        "",
        "| frames | gif fps | GIF KB | total s (median) | min | rollout + render s | "
        "GIF encode s | first call s (compile incl.) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in result["gif"]:
        kind = "every simulation frame" if r["every_frame"] else "one per env step"
        lines.append(
            f"| {r['frames']} ({kind}) | {r['fps']:g} | {r['gif_bytes'] / 1024:,.0f} | "
            f"{r['total_s']:.2f} | {r['total_min_s']:.2f} | {r['rollout_render_s']:.2f} | "
            f"{r['encode_s']:.2f} | {r['first_call_s']:.1f} |"
        )
    lines += ["", f"Total wall time {result['wall_s']:.0f} s.", ""]
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[8, 64, 256])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--skip-peer", action="store_true", help="skip highway-env")
    parser.add_argument("--out", default=None, help="write OUT.json and OUT.md")
    args = parser.parse_args(argv)
    t_start = time.perf_counter()
    load_start = [round(x, 2) for x in os.getloadavg()]
    env, params = jaxhighway.make("highway-v0")
    frames = bench_frames(env, params, args.batches, args.repeats)
    with tempfile.TemporaryDirectory() as tmp:
        gif = bench_gif(env, params, args.repeats, tmp)
    if not args.skip_peer:
        frames.append(bench_highway_env(60))
    result = {
        "machine": {
            "cpu": cpu_name(), "cores": len(os.sched_getaffinity(0)), "jax": jax.__version__,
            "backend": jax.default_backend(), "python": platform.python_version(),
            "load_start": load_start, "load_end": [round(x, 2) for x in os.getloadavg()],
            "frame": "600x150 px", "vehicles": env.env_config.num_vehicles,
        },
        "repeats": args.repeats,
        "frames": frames,
        "gif": gif,
        "wall_s": time.perf_counter() - t_start,
    }  # fmt: skip
    md = to_markdown(result)
    print(md)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.with_suffix(".json").write_text(json.dumps(result, indent=2))
        out.with_suffix(".md").write_text(md)


if __name__ == "__main__":
    main()
