"""Data-parallel training: the envs of every seed split over local devices, gradients
summed across them.

The learners' `make_train_fns(config, num_devices=D)` build functions that work on one
device's share of the envs (`num_envs / D`, contiguous in the global env order) and reduce
with collectives over the mesh axis `AXIS`; `Collectives` holds those reductions, which
are plain identities when D = 1, so the single-device functions need no mesh. Everything
random is drawn per *global* env index (one key per env from the same split on every
device), minibatches are stratified per env, and losses are global sums over global
counts, so a run gives the same updates on any device count up to float rounding.

On CPU the devices are `jaxhighway.cpu.use_cpu_cores()`'s host devices,
one per core; on GPU, the local GPUs.
"""

import dataclasses
import os
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

import jaxhighway.cpu

AXIS = jaxhighway.cpu.ENV_AXIS


class Collectives(NamedTuple):
    """Cross-device reductions for a batch of `num_envs` envs split over `num_devices`."""

    num_envs: int
    num_devices: int

    @property
    def local_envs(self) -> int:
        """Envs on each device."""
        return self.num_envs // self.num_devices

    def psum(self, x: Any) -> Any:
        """Sum of `x` (a pytree) over the devices, as one all-reduce per dtype (each is
        a synchronisation, and across processes a message)."""
        if self.num_devices == 1:
            return x
        leaves, treedef = jax.tree.flatten(x)
        out = list(leaves)
        for dtype in dict.fromkeys(leaf.dtype for leaf in leaves):  # the same order everywhere
            idx = [i for i, leaf in enumerate(leaves) if leaf.dtype == dtype]
            flat = jax.lax.psum(jnp.concatenate([leaves[i].reshape(-1) for i in idx]), AXIS)
            for i, piece in zip(
                idx, jnp.split(flat, np.cumsum([leaves[i].size for i in idx])[:-1]), strict=True
            ):
                out[i] = piece.reshape(leaves[i].shape)
        return jax.tree.unflatten(treedef, out)

    def local(self, x: jax.Array) -> jax.Array:
        """This device's rows of a (num_envs, ...) array -> (local_envs, ...)."""
        if self.num_devices == 1:
            return x
        start = jax.lax.axis_index(AXIS) * self.local_envs
        return jax.lax.dynamic_slice_in_dim(x, start, self.local_envs)

    def env_keys(self, key: jax.Array) -> jax.Array:
        """One key per env of this device, (local_envs,): rows of `split(key, num_envs)`,
        so env e draws the same numbers on any device count."""
        return self.local(jax.random.split(key, self.num_envs))


def collectives(num_envs: int, num_devices: int) -> Collectives:
    """`Collectives` for `num_envs` envs on `num_devices` devices.

    Raises:
        ValueError: `num_devices` < 1 or not dividing `num_envs`.
    """
    if num_devices < 1 or num_envs % num_devices:
        raise ValueError(
            f"num_envs={num_envs} is not divisible by num_devices={num_devices}: each "
            "device steps an equal share of the envs"
        )
    return Collectives(num_envs, num_devices)


def check_devices(num_envs: int, num_devices: int) -> None:
    """ValueError unless `num_devices` is in 1..len(jax.devices()) and divides
    `num_envs` (before anything is compiled)."""
    available = jax.devices()
    if not 1 <= num_devices <= len(available):
        kind = available[0].platform.upper()
        raise ValueError(
            f"num_devices={num_devices}: this process has {len(available)} {kind} "
            f"device(s), allowed 1..{len(available)} (on CPU, jaxhighway.cpu.use_cpu_cores "
            "makes one per core before JAX starts)"
        )
    collectives(num_envs, num_devices)


def mesh(num_devices: int) -> jax.sharding.Mesh:
    """1-D mesh over the first `num_devices` of `jax.devices()`, axis `AXIS`."""
    return jaxhighway.cpu.env_mesh(jax.devices()[:num_devices])


def specs(tree: Any, env_fields: Sequence[str], seed_axes: int = 1) -> Any:
    """PartitionSpecs of a learner's runner state (a NamedTuple): the leaves of
    `env_fields` split along their env axis (after `seed_axes` leading seed axes), every
    other leaf replicated."""
    split = PartitionSpec(*([None] * seed_axes), AXIS)

    def spec(name, value):
        leaf = split if name in env_fields else PartitionSpec()
        return jax.tree.map(lambda _: leaf, value)

    return type(tree)(*(spec(n, v) for n, v in zip(tree._fields, tree, strict=True)))


def shardings(spec_tree: Any, device_mesh: jax.sharding.Mesh) -> Any:
    """NamedShardings of a PartitionSpec tree on `device_mesh`."""
    return jax.tree.map(
        lambda s: NamedSharding(device_mesh, s),
        spec_tree,
        is_leaf=lambda x: isinstance(x, PartitionSpec),
    )


def shard(fn: Callable, device_mesh: jax.sharding.Mesh, in_specs: Any, out_specs: Any) -> Callable:
    """`fn` (written for one device's share, with `Collectives`) over the whole batch.

    `check_vma=False`: the env's loops carry values that vary per device beside ones
    that do not, and each device runs its own loops (no cross-device predicate).
    """
    if device_mesh.size == 1:
        return fn
    return jax.shard_map(
        fn, mesh=device_mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False
    )


def place(tree: Any, env_fields: Sequence[str], device_mesh: jax.sharding.Mesh) -> Any:
    """A runner state (leading seed axis) laid out over `device_mesh` (`specs`); as it
    is on one device."""
    if device_mesh.size == 1:
        return tree
    return jax.device_put(tree, shardings(specs(tree, env_fields), device_mesh))


def chunk_runner(
    update_step: Callable,
    runner_state: Any,
    env_fields: Sequence[str],
    device_mesh: jax.sharding.Mesh,
    updates: int,
    compiler_options: dict | None = None,
) -> Callable:
    """Jitted `runner_state -> (runner_state, metrics)`: `updates` scanned calls of
    `update_step` (one device's share, `Collectives`) for every seed, over the devices
    of `device_mesh`; the state is donated. Metrics are replicated: (num_seeds, updates).
    `runner_state`: an example (e.g. from `jax.eval_shape`) for the layout."""
    body = jax.vmap(lambda rs: jax.lax.scan(update_step, rs, None, updates))
    spec = specs(runner_state, env_fields)
    body = shard(body, device_mesh, (spec,), (spec, PartitionSpec()))
    return jax.jit(body, donate_argnums=0, compiler_options=compiler_options)


def use_devices(num_devices: int | None, num_envs: int, num_processes: int = 1) -> int:
    """Pick the devices to train on, before JAX starts: on CPU `num_devices` host devices
    (`jaxhighway.cpu.use_cpu_cores`; None: one per core), on GPU the first `num_devices`
    GPUs (None: all); under jax.distributed (`num_processes` > 1) the count is over all
    processes, an equal share on each. With None the count is lowered to the largest that
    divides `num_envs` (in one process); an explicit count must divide it.

    Returns:
        The device count.

    Raises:
        ValueError: `num_devices` < 1, more than the process has, not dividing `num_envs`,
            or not shared equally by the processes (before anything is compiled).
    """
    from jax._src import xla_bridge

    if num_devices is not None and num_devices < 1:
        raise ValueError(f"num_devices must be >= 1, got {num_devices}")
    if num_devices is not None and num_devices % num_processes:
        raise ValueError(
            f"num_devices={num_devices} is not divisible by num_processes={num_processes}"
        )
    if not xla_bridge.backends_are_initialized():
        local = None if num_devices is None else num_devices // num_processes
        jaxhighway.cpu.use_cpu_cores(local)
    n = len(jax.devices()) if num_devices is None else num_devices
    if num_devices is None and num_processes == 1:
        while num_envs % n:
            n -= 1
    check_devices(num_envs, n)
    if num_processes > 1 and n != len(jax.devices()):
        raise ValueError(
            f"num_devices={n}: a jax.distributed run uses every device of its processes "
            f"({len(jax.devices())})"
        )
    return n


@dataclasses.dataclass(frozen=True)
class DeviceArgs:
    """A training script's devices and, under jax.distributed, its processes."""

    num_devices: int | None = None
    """Devices the envs and gradients are split over, in all processes (None: every one,
    one per CPU core or each GPU; 1: one multi-threaded device). Same updates on any
    count, up to float rounding."""
    num_processes: int | None = None
    """Processes of a jax.distributed run, e.g. one per host (None: $JAX_NUM_PROCESSES,
    or 1). Every process runs the same command with its own --process-id; process 0
    writes the run directory and evaluates."""
    process_id: int | None = None
    """This process's index in 0..num_processes-1 (None: $JAX_PROCESS_ID, or 0)."""
    coordinator_address: str | None = None
    """host:port where process 0 listens (None: $JAX_COORDINATOR_ADDRESS)."""
    coordinator_timeout: int = 120
    """Seconds to wait for every process to join before failing."""


def start(args: DeviceArgs, num_envs: int) -> int:
    """Join the jax.distributed run that `args` describes (if any), then `use_devices`;
    before JAX starts. Flags left None are read from JAX_NUM_PROCESSES, JAX_PROCESS_ID
    and JAX_COORDINATOR_ADDRESS. On CPU the processes all-reduce with gloo.

    Returns:
        The device count, over all processes.

    Raises:
        ValueError: a process count < 1, a process id out of range, a coordinator address
            that is not host:port, or a bad device count (`use_devices`), before anything
            is compiled.
    """
    num_processes = _flag(args.num_processes, "JAX_NUM_PROCESSES", 1, "num_processes")
    if num_processes < 1:
        raise ValueError(f"num_processes must be >= 1, got {num_processes}")
    if num_processes > 1:
        process_id = _flag(args.process_id, "JAX_PROCESS_ID", 0, "process_id")
        if not 0 <= process_id < num_processes:
            raise ValueError(
                f"process_id={process_id}: allowed 0..{num_processes - 1} (num_processes="
                f"{num_processes})"
            )
        address = args.coordinator_address or os.environ.get("JAX_COORDINATOR_ADDRESS")
        host, _, port = (address or "").rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(
                f"coordinator_address={address!r}: a jax.distributed run needs process 0's "
                "host:port (--coordinator-address or JAX_COORDINATOR_ADDRESS)"
            )
        if args.num_devices is not None and args.num_devices % num_processes:
            raise ValueError(
                f"num_devices={args.num_devices} is not divisible by num_processes="
                f"{num_processes}: each process holds an equal share"
            )
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(
            address, num_processes, process_id, initialization_timeout=args.coordinator_timeout
        )
    return use_devices(args.num_devices, num_envs, num_processes)


def _flag(value: int | None, variable: str, default: int, name: str) -> int:
    if value is not None:
        return value
    text = os.environ.get(variable, str(default))
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"{name}: ${variable}={text!r} is not an integer") from None


def host(tree: Any) -> Any:
    """NumPy copies of a pytree of replicated arrays (metrics, network parameters), also
    when they span processes (each process reads its own copy)."""

    def get(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(x.addressable_data(0))
        return np.asarray(x)

    return jax.tree.map(get, tree)


def compile_chunks(
    init: Callable,
    update_step: Callable,
    keys: jax.Array,
    env_fields: Sequence[str],
    num_devices: int,
    updates: int,
) -> tuple[Any, Callable]:
    """The training scripts' start: `vmap(init)(keys)` laid out over the first
    `num_devices` devices, and `chunk_runner(update_step, ..., updates)` compiled for it
    (ahead of time, so its compile time can be reported apart).

    Returns:
        (runner_state, run_chunk), `run_chunk(runner_state) -> (runner_state, metrics)`.
    """
    device_mesh = mesh(num_devices)
    key_data = np.asarray(jax.random.key_data(keys))  # the same host value in every process

    def init_all(data):
        return jax.vmap(init)(jax.random.wrap_key_data(data))

    if device_mesh.size == 1:
        runner_state = jax.jit(init_all)(key_data)
    elif jax.process_count() == 1:
        # Made on one device, then copied into place: the init program partitioned over
        # several XLA:CPU devices (out_shardings) intermittently wedged XLA:CPU's thread
        # pool on 2 cores (every thread waiting, nothing running) with 5 seeds x 1024 envs.
        layout = shardings(specs(jax.eval_shape(init_all, key_data), env_fields), device_mesh)
        runner_state = jax.device_put(jax.jit(init_all)(key_data), layout)
    else:  # made in place: each process holds only its own devices' shards
        layout = shardings(specs(jax.eval_shape(init_all, key_data), env_fields), device_mesh)
        runner_state = jax.jit(init_all, out_shardings=layout)(key_data)
    run_chunk = chunk_runner(
        update_step, runner_state, env_fields, device_mesh, updates,
        jaxhighway.compiler_options(),
    )  # fmt: skip
    return jax.block_until_ready(runner_state), run_chunk.lower(runner_state).compile()
