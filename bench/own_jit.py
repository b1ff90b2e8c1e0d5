"""Throughput of `env.step` inside the caller's own `jax.jit`, with and without
`jaxhighway.compiler_options()`, measured side by side (alternating runs).

This is how research code calls the env (gymnax's contract): a PureJaxRL-style rollout,
`jax.jit` of a `lax.scan` over `jax.vmap(env.step)`, on one XLA device (what a script gets
when it does nothing special). The top-level `env.step` compiles with the options; inside
your jit, they apply only if you pass them to your own top-level `jax.jit`.

    python bench/own_jit.py                               # ~3 min on 2 CPU cores
    python bench/own_jit.py --envs highway-v0 --num-envs 1024 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import jax

_BENCH_DIR = Path(__file__).resolve().parent
sys.path.insert(0, str(_BENCH_DIR.parent))
sys.path.insert(0, str(_BENCH_DIR))

from peers import MULTI_AGENT_CONFIG  # noqa: E402
from throughput_report import hardware_info, hardware_line  # noqa: E402

import jaxhighway  # noqa: E402

SETUPS = {
    "highway-v0": ("highway-v0", None),
    "highway-fast-v0": ("highway-fast-v0", None),
    "multi-agent": ("highway-v0", MULTI_AGENT_CONFIG),
}


def build(env, params, num_envs: int, steps: int, options):
    """(jitted rollout, initial carry): `steps` of `vmap(env.step)` in a `lax.scan`,
    random actions, auto-reset included, jitted with `options`."""
    keys = jax.random.split(jax.random.key(0), num_envs)
    _, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

    def rollout(carry):
        def body(carry, _):
            state, key = carry
            key, k_act, k_step = jax.random.split(key, 3)
            action = jax.random.randint(k_act, (num_envs, *env.action_shape), 0, env.num_actions)
            keys = jax.random.split(k_step, num_envs)
            _, state, reward, *_ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                keys, state, action, params
            )
            return (state, key), reward.sum()

        return jax.lax.scan(body, carry, None, length=steps)

    return jax.jit(rollout, compiler_options=options), (state, jax.random.key(1))


def measure(fn, carry, num_envs: int, steps: int) -> float:
    """env-steps/s of one timed run (compiled and warmed up by the caller)."""
    start = time.perf_counter()
    jax.block_until_ready(fn(carry))
    return num_envs * steps / (time.perf_counter() - start)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", nargs="*", default=list(SETUPS), choices=list(SETUPS))
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--steps", type=int, default=8)
    p.add_argument("--repeats", type=int, default=5, help="alternating timed runs per variant")
    p.add_argument("--out", default=None, help="write <out>.json and <out>.md")
    args = p.parse_args(argv)
    options = jaxhighway.compiler_options()
    rows = []
    for name in args.envs:
        env_id, config = SETUPS[name]
        env, params = jaxhighway.make(env_id, config)
        variants = {"your jit, no options": None, "your jit + compiler_options()": options}
        fns, compile_s = {}, {}
        for label, opts in variants.items():
            fn, carry = build(env, params, args.num_envs, args.steps, opts)
            start = time.perf_counter()
            fn = fn.lower(carry).compile()
            compile_s[label] = time.perf_counter() - start
            jax.block_until_ready(fn(carry))  # warm-up
            fns[label] = (fn, carry)
        rates = {label: [] for label in variants}
        for _ in range(args.repeats):
            for label, (fn, carry) in fns.items():
                rates[label].append(measure(fn, carry, args.num_envs, args.steps))
        base = statistics.median(rates["your jit, no options"])
        for label in variants:
            median = statistics.median(rates[label])
            rows.append({"setup": name, "variant": label, "num_envs": args.num_envs,
                         "env_steps_per_s": round(median, 1), "ratio": round(median / base, 3),
                         "compile_s": round(compile_s[label], 2),
                         "runs": [round(r, 1) for r in rates[label]]})  # fmt: skip
            print(f"{name:16s} {label:32s} {median:10,.0f} env-steps/s  x{median / base:.2f}"
                  f"  (compile {compile_s[label]:.1f} s)", flush=True)  # fmt: skip
    head = "| setup | variant | envs | env-steps/s (median) | vs no options | compile [s] |"
    lines = [hardware_line(hardware_info()), "", head, "|---|---|---:|---:|---:|---:|"]
    lines += [f"| {r['setup']} | {r['variant']} | {r['num_envs']} | {r['env_steps_per_s']:,.0f} "
              f"| {r['ratio']:.2f}x | {r['compile_s']:.1f} |" for r in rows]  # fmt: skip
    print("\n".join(lines))
    if args.out:
        Path(args.out + ".json").write_text(
            json.dumps({"options": options, "rows": rows}, indent=1)
        )
        Path(args.out + ".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
