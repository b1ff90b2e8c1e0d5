"""What `bit_exact=True` costs: float64 env-steps/s of highway-v0, default vs bit-exact.

Each mode runs in its own process, because bit-exact needs XLA started with
`XLA_FLAGS=--xla_cpu_max_isa=AVX` (no FMA), which applies to the whole process:

- `float64`: the default float64 mode;
- `float64, no FMA`: the same code with the bit-exact XLA flag (what the flag alone costs);
- `bit_exact`: `make(..., bit_exact=True)` with the flag.

Per mode and `num_envs`: one jitted `lax.scan` of T random-action steps over vmapped envs
(`step_auto_reset`), compile timed apart, median of `--repeats` timed runs.

    python bench/bit_exact_cost.py
    python bench/bit_exact_cost.py --num-envs 1 64 --out bench/results/bit_exact_cost
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time

MODES = {
    "float64": ("", False),
    "float64, no FMA": ("--xla_cpu_max_isa=AVX", False),
    "bit_exact": ("--xla_cpu_max_isa=AVX", True),
}


def measure(num_envs: int, steps: int, repeats: int, bit_exact: bool) -> dict:
    """env-steps/s of one mode in this process (called in the child)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxhighway

    env, params = jaxhighway.make("highway-v0", bit_exact=bit_exact)

    def run(key):
        keys = jax.random.split(key, num_envs)
        _, states = jax.vmap(env.reset_env, (0, None))(keys, params)

        def body(carry, _):
            states, key = carry
            key, k_act, k_step = jax.random.split(key, 3)
            actions = jax.random.randint(k_act, (num_envs,), 0, env.num_actions)
            out = jax.vmap(env.step_auto_reset, (0, 0, 0, None))(
                jax.random.split(k_step, num_envs), states, actions, params
            )
            return (out[1], key), out[2]

        return jax.lax.scan(body, (states, key), None, length=steps)[1]

    fn = jax.jit(run, compiler_options=jaxhighway.compiler_options())
    key = jax.random.key(0)
    t0 = time.perf_counter()
    compiled = fn.lower(key).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(key))
    rates = []
    for i in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(jax.random.key(i + 1)))
        rates.append(num_envs * steps / (time.perf_counter() - t0))
    return {"compile_s": round(compile_s, 2), "env_steps_per_s": statistics.median(rates)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--num-envs", type=int, nargs="+", default=[1, 64])
    p.add_argument("--steps", type=int, default=10, help="scan length T")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", help="write <out>.json and <out>.md")
    p.add_argument("--child", nargs=2, metavar=("NUM_ENVS", "BIT_EXACT"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        row = measure(int(args.child[0]), args.steps, args.repeats, args.child[1] == "1")
        print(json.dumps(row))
        return
    rows = []
    for n in args.num_envs:
        for mode, (flag, bit_exact) in MODES.items():
            flags = f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()
            env = {**os.environ, "XLA_FLAGS": flags} if flags else dict(os.environ)
            cmd = [sys.executable, __file__, "--steps", str(args.steps)]
            cmd += ["--repeats", str(args.repeats), "--child", str(n), str(int(bit_exact))]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if out.returncode:
                sys.exit(f"{mode} num_envs={n} failed:\n{out.stderr[-3000:]}")
            row = {"mode": mode, "num_envs": n, **json.loads(out.stdout.strip().splitlines()[-1])}
            rows.append(row)
            print(
                f"{mode:>16} num_envs={n:>5}: {row['env_steps_per_s']:,.1f} env-steps/s "
                f"(compile {row['compile_s']} s)",
                flush=True,
            )
    lines = ["| mode | num_envs | env-steps/s | vs float64 | compile [s] |", "|---" * 5 + "|"]
    for r in rows:
        base = next(b for b in rows if b["num_envs"] == r["num_envs"] and b["mode"] == "float64")
        lines.append(
            f"| {r['mode']} | {r['num_envs']} | {r['env_steps_per_s']:,.1f} | "
            f"{r['env_steps_per_s'] / base['env_steps_per_s']:.2f}x | {r['compile_s']} |"
        )
    table = "\n".join(lines)
    print(table)
    if args.out:
        meta = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
        with open(args.out + ".json", "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=1)
        with open(args.out + ".md", "w") as f:
            f.write(table + "\n")


if __name__ == "__main__":
    main()
