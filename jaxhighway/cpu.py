"""Running env batches on every CPU core: one XLA host device per core, the batch split
across them with `jax.shard_map`.

On XLA:CPU one device runs each of the simulator's many small per-frame kernels split
over the cores, and the splitting and joining cost about as much as the cores gain. With
one host device per core, each device steps its own share of the envs with no
synchronisation until the end: highway-v0 at 1024 envs on 2 cores ran ~2x as fast (about
5.3k -> 10.3k env-steps/s in alternating runs; with `chunked` as well,
`bench/env_throughput.py` measured 4,376 on one device and 10,753 on two). In jax 0.10.2
the devices share XLA's process-wide pool of one thread per core (the flag below no longer
keeps a device to one thread), so the gain is the pool's better filling, not one core
per device: IPPO training, whose matrix products already use both threads on one device,
gained 1.37x (docs/training.md).

    import jaxhighway.cpu
    jaxhighway.cpu.use_cpu_cores()        # before anything touches a JAX array
    import jax
    ...
    step = jax.jit(jax.shard_map(per_device_fn, mesh=jaxhighway.cpu.env_mesh(),
                                 in_specs=P("envs"), out_specs=P("envs"), check_vma=False))

`check_vma=False` because the env's loop carries mix values that vary per device with
ones that do not; each device runs its own loops (no cross-device predicate), which is
what makes the split fast.
"""

import os

import jax
import numpy as np
from jax.sharding import Mesh

ENV_AXIS = "envs"


def usable_cores() -> int:
    """Number of CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def use_cpu_cores(num_devices: int | None = None) -> int:
    """Expose `num_devices` XLA host devices (default: one per core).

    Sets `XLA_FLAGS` (`--xla_force_host_platform_device_count`,
    `--xla_cpu_multi_thread_eigen=false`), which XLA reads once, when its CPU backend
    starts. Use it with code that splits its batch over `jax.devices()` (see `env_mesh`).
    With `num_devices=1` nothing changes.

    Returns:
        The number of devices.

    Raises:
        ValueError: `num_devices` < 1.
        RuntimeError: JAX's backends are already initialised (call it first).
    """
    from jax._src import xla_bridge

    n = usable_cores() if num_devices is None else int(num_devices)
    if n < 1:
        raise ValueError(f"num_devices must be >= 1, got {num_devices}")
    if n == 1:  # one device keeps XLA's own multi-threaded kernels
        return 1
    if xla_bridge.backends_are_initialized():
        raise RuntimeError(
            "use_cpu_cores must run before JAX initialises its backends (before the "
            "first jax array or jax.devices() call)"
        )
    flags = [
        f
        for f in os.environ.get("XLA_FLAGS", "").split()
        if not f.startswith(("--xla_force_host_platform_device_count", "--xla_cpu_multi_thread"))
    ]
    flags += [f"--xla_force_host_platform_device_count={n}", "--xla_cpu_multi_thread_eigen=false"]
    os.environ["XLA_FLAGS"] = " ".join(flags)
    return n


def env_mesh(devices=None) -> Mesh:
    """1-D mesh with axis `ENV_AXIS` over `devices` (default: all of `jax.devices()`)."""
    return Mesh(np.asarray(jax.devices() if devices is None else devices), (ENV_AXIS,))


def chunked(fn, chunk_size: int):
    """`fn` over the leading (env) axis of its arguments in sequential chunks.

    `fn` maps batched pytrees (leading axis = envs) to batched pytrees, e.g. a vmapped
    `env.step_auto_reset` with `params` closed over. The batch is cut into chunks of
    `chunk_size` envs that `jax.lax.map` steps one after the other, so that one chunk's
    ~20 per-vehicle arrays stay in the CPU caches through the frame loop (highway-v0 at
    1024 envs on 2 cores, alternating runs: ~10.8k -> ~12.5k env-steps/s with chunks of
    64). Batches not larger than `chunk_size`, or not divisible by it, run in one piece.

    Raises:
        ValueError: `chunk_size` < 1.
    """
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")

    def run(*args):
        n = jax.tree.leaves(args)[0].shape[0]
        if n <= chunk_size or n % chunk_size:
            return fn(*args)

        def split(x):
            return x.reshape(n // chunk_size, chunk_size, *x.shape[1:])

        out = jax.lax.map(lambda a: fn(*a), jax.tree.map(split, args))
        return jax.tree.map(lambda x: x.reshape(n, *x.shape[2:]), out)

    return run
