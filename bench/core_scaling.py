"""How much a second CPU core can give: the same env rollout in one process pinned to one
core, then in one pinned process per core at the same time.

Each process is one XLA device stepping its own envs exactly as `bench/env_throughput.py`
does on one device (`build_rollout`: a scan of vmapped `step_auto_reset` with random
actions, chunks of `--chunk-envs`, jaxhighway's compiler options). Nothing is shared
between the processes, so the sum of their rates when they run together is an upper bound
for any one-process split of the same work over the cores (`jaxhighway.cpu`, the training
scripts' data-parallel mode): what the hardware gives, not what XLA's threading does.

The processes compile and warm up first, then start their timed runs together.

    python bench/core_scaling.py                                  # multi-agent, merge-v0
    python bench/core_scaling.py --cases highway-v0 --num-envs 512 --out bench/results/x
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

_BENCH_DIR = Path(__file__).resolve().parent
sys.path.insert(0, str(_BENCH_DIR.parent))  # jaxhighway from the repo checkout
sys.path.insert(0, str(_BENCH_DIR))  # env_throughput.py, throughput_report.py
CHILD_FLAG = "--child"


def _child(case: str, num_envs: int, steps: int, repeats: int, chunk_envs: int,
           core: int) -> None:  # fmt: skip
    """One pinned process: compile, say 'ready', wait for a line, time, print JSON."""
    os.sched_setaffinity(0, {core})  # before JAX starts its backend
    import jax
    from env_throughput import ENV_CASES, build_rollout, initial_carry, reset_batch

    import jaxhighway

    spec = ENV_CASES[case]
    env, params = jaxhighway.make(spec["env_id"], config=spec["config"])
    carry = initial_carry(*reset_batch(env, params, num_envs, 0), num_envs, 0)
    rollout = jax.jit(build_rollout(env, num_envs, steps, chunk_envs), donate_argnums=0,
                      compiler_options=jaxhighway.compiler_options())  # fmt: skip
    compiled = rollout.lower(carry, params).compile()
    carry = jax.block_until_ready(compiled(carry, params))  # warm-up
    print("ready", flush=True)
    sys.stdin.readline()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        carry = jax.block_until_ready(compiled(carry, params))
        rates.append(num_envs * steps / (time.perf_counter() - t0))
    print(json.dumps({"core": core, "rates": rates}), flush=True)


def run_together(case: str, cores: list[int], args) -> list[dict]:
    """Start one pinned child per core; release their timed runs at the same moment."""
    cmd = [sys.executable, __file__, CHILD_FLAG, case, str(args.num_envs), str(args.steps),
           str(args.repeats), str(args.chunk_envs)]  # fmt: skip
    procs = [
        subprocess.Popen(
            [*cmd, str(core)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )  # fmt: skip
        for core in cores
    ]
    try:
        for p in procs:
            line = p.stdout.readline()
            if line.strip() != "ready":
                raise SystemExit(f"child failed before its timed runs: {line!r}")
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        results = [json.loads(p.stdout.readline()) for p in procs]
        for p in procs:
            if p.wait() != 0:
                raise SystemExit(f"child exited with {p.returncode}")
    finally:  # no child is left waiting for its start line
        for p in procs:
            if p.poll() is None:
                p.kill()
    return results


def measure(case: str, cores: list[int], args) -> dict:
    alone = run_together(case, cores[:1], args)[0]
    together = run_together(case, cores, args)
    alone_rate = statistics.median(alone["rates"])
    each = [statistics.median(r["rates"]) for r in together]
    return {
        "case": case,
        "num_envs_per_process": args.num_envs,
        "steps": args.steps,
        "repeats": args.repeats,
        "chunk_envs": args.chunk_envs,
        "cores": cores,
        "alone_env_steps_per_s": alone_rate,
        "together_env_steps_per_s": each,
        "together_sum": sum(each),
        "scaling": sum(each) / alone_rate,
    }


def table(results: list[dict]) -> str:
    n = len(results[0]["cores"])
    lines = [
        f"| setup | envs per process | one core alone | {n} cores together, each | sum | scaling |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        each = " / ".join(f"{x:,.0f}" for x in r["together_env_steps_per_s"])
        lines.append(
            f"| {r['case']} | {r['num_envs_per_process']} | {r['alone_env_steps_per_s']:,.0f} "
            f"| {each} | {r['together_sum']:,.0f} | {r['scaling']:.2f}x |"
        )
    return "\n".join(lines)


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["multi-agent", "merge-v0"],
                        help="setups of bench/env_throughput.py's ENV_CASES")  # fmt: skip
    parser.add_argument("--num-envs", type=int, default=512, help="envs per process")
    parser.add_argument("--steps", type=int, default=16, help="scan length of a timed run")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs (median)")
    parser.add_argument("--chunk-envs", type=int, default=64)
    parser.add_argument("--out", default=None, help="write <out>.json and <out>.md")
    args = parser.parse_args(argv)
    if min(args.num_envs, args.steps, args.repeats) < 1 or args.chunk_envs < 0:
        parser.error("--num-envs, --steps, --repeats must be >= 1 and --chunk-envs >= 0")
    from env_throughput import ENV_CASES

    unknown = [c for c in args.cases if c not in ENV_CASES]
    if unknown:
        parser.error(f"unknown --cases {unknown}; allowed: {list(ENV_CASES)}")
    return args


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2:
        raise SystemExit(f"needs at least 2 usable cores, this process has {cores}")
    from throughput_report import hardware_info, hardware_line

    results = []
    for case in args.cases:
        print(f"{case}: one core alone, then {len(cores)} cores together ...", flush=True)
        results.append(measure(case, cores, args))
    md = f"{hardware_line(hardware_info())}\n\n{table(results)}\n"
    print(md)
    if args.out:
        Path(f"{args.out}.json").write_text(json.dumps(results, indent=2) + "\n")
        Path(f"{args.out}.md").write_text(md)
    return results


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == CHILD_FLAG:
        case, *nums = sys.argv[2:]
        _child(case, *map(int, nums))
    else:
        main()
