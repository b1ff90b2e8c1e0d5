"""The accelerator path of `bench/env_throughput.py`: what a GPU run measures.

On a CUDA (or any non-CPU) backend the benchmark steps every env on one device at once:
no `jaxhighway.cpu` split over host devices, no sequential chunks (they keep a CPU core's
caches warm; a GPU wants the whole batch in one kernel), no CPU compiler options, and
batches up to 65,536 envs with longer scans. Each measurement also reports memory: the
compiled rollout's buffers (`memory_analysis`: arguments, outputs and temporaries, on
every backend) and, where the device reports it, the peak of its allocator.

`--accelerator-path` takes this path on the CPU backend too, so that it is checked
without a GPU (with small batches: the defaults below are sized for a GPU).
"""

import contextlib
from typing import Any

import jax

# Batch sizes and scan lengths T of the accelerator path (a run is num_envs * T steps:
# 131k to 2.1M env-steps, a fraction of a second to a few seconds on one H100).
ACCELERATOR_NUM_ENVS = (1024, 4096, 16384, 65536)
ACCELERATOR_STEPS = {1024: 128, 4096: 128, 16384: 64, 65536: 32}

MIB = 2.0**20


def accelerator_steps(num_envs: int) -> int:
    """Scan length T for `num_envs` on the accelerator path: the table's, else that of
    the largest listed batch below it (of the smallest for smaller batches)."""
    if num_envs in ACCELERATOR_STEPS:
        return ACCELERATOR_STEPS[num_envs]
    below = [n for n in ACCELERATOR_STEPS if n <= num_envs]
    return ACCELERATOR_STEPS[max(below)] if below else ACCELERATOR_STEPS[min(ACCELERATOR_STEPS)]


def tree_mib(tree: Any) -> float:
    """Bytes of a pytree's arrays [MiB]."""
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree)) / MIB


def memory_report(compiled, state_mib: float, device=None) -> dict[str, float | None]:
    """Memory of one compiled rollout [MiB].

    - `state_mib`: its carry (env states, observations, keys; `tree_mib` of it);
    - `argument_mib`, `output_mib`, `temp_mib`: XLA's buffer assignment
      (`compiled.memory_analysis()`), None where the backend gives none;
    - `peak_mib`, `limit_mib`: the device allocator's peak and limit since the process
      started (`device.memory_stats()`: GPUs and TPUs; None on the CPU).
    """
    out: dict[str, float | None] = {"state_mib": state_mib}
    analysis = None
    with contextlib.suppress(AttributeError, NotImplementedError, RuntimeError):
        analysis = compiled.memory_analysis()  # None or unimplemented on some backends
    for key, attr in (
        ("argument_mib", "argument_size_in_bytes"),
        ("output_mib", "output_size_in_bytes"),
        ("temp_mib", "temp_size_in_bytes"),
    ):
        value = getattr(analysis, attr, None)
        out[key] = None if value is None else value / MIB
    stats = (device or jax.devices()[0]).memory_stats()
    peak = stats.get("peak_bytes_in_use") if stats else None
    limit = stats.get("bytes_limit") if stats else None
    out["peak_mib"] = None if peak is None else peak / MIB
    out["limit_mib"] = None if limit is None else limit / MIB
    return out


def memory_cell(memory: dict[str, float | None] | None) -> str:
    """`temp / state [/ peak]` MiB for the results table."""
    if not memory:
        return "n/a"

    def fmt(x):
        return "n/a" if x is None else f"{x:,.1f}"

    cell = f"{fmt(memory.get('temp_mib'))} / {fmt(memory.get('state_mib'))}"
    if memory.get("peak_mib") is not None:
        cell += f" / {fmt(memory['peak_mib'])}"
    return cell
