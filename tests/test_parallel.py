"""Tests of algos/parallel.py and algos/replay.py: data-parallel training gives the same
updates on 1 and 2 devices, the per-env replay keeps and samples what it should, and bad
device counts fail before anything is compiled.

The 2-device runs need XLA host devices made before JAX starts, so they run in a
subprocess (`jaxhighway.cpu.use_cpu_cores(2)`).
"""

import csv
import os
import socket
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from helpers import PPO_TINY_SETUP

from algos import ippo, parallel

REPO = Path(__file__).resolve().parents[1]

SAME_UPDATES = f"""
import sys
sys.path[:0] = [{str(REPO)!r}, {str(REPO / "tests")!r}]
import jaxhighway.cpu
jaxhighway.cpu.use_cpu_cores(2)
import jax
import numpy as np
from helpers import PPO_TINY_SETUP
from algos import dqn, ippo, mappo, parallel

setup = {{**PPO_TINY_SETUP, "num_envs": 4, "total_timesteps": 4 * 8 * 3}}
keys = jax.random.split(jax.random.key(0), 2)  # two seeds, vmapped
for algo in [{{"ippo": ippo, "mappo": mappo}}[n] for n in sys.argv[1:] if n != "dqn"]:
    config = algo.Config(**setup)
    runs = []
    for num_devices in (1, 2):
        fns = algo.make_train_fns(config, num_devices=num_devices)
        mesh = parallel.mesh(num_devices)
        fields = ippo.RunnerState.ENV_FIELDS
        state = parallel.place(jax.jit(jax.vmap(fns.init))(keys), fields, mesh)
        run = parallel.chunk_runner(fns.update_step, state, fields, mesh, fns.num_updates)
        state, metrics = run(state)
        assert len(state.last_obs.sharding.device_set) == num_devices
        runs.append(jax.device_get((state.train_state.params, state.last_obs, metrics)))
    (params1, obs1, m1), (params2, obs2, m2) = runs
    np.testing.assert_allclose(obs1, obs2, atol=1e-5)
    for a, b in zip(jax.tree.leaves(params1), jax.tree.leaves(params2), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    changed = jax.tree.leaves(jax.tree.map(lambda a, b: np.abs(a - b).max(), params1,
                              jax.device_get(jax.vmap(fns.init)(keys).train_state.params)))
    assert max(changed) > 1e-4, "training did not move the parameters"
    for k in m1:
        np.testing.assert_allclose(m1[k], m2[k], rtol=1e-3, atol=1e-5, err_msg=k)
    np.testing.assert_array_equal(m1["episodes"], m2["episodes"])

if "dqn" not in sys.argv:
    print("same updates")
    sys.exit()
# IDQN (3 agents), 2 seeds x 12 iterations on 4 envs (12 transitions each): learning
# from the second, once the replay holds learning_starts=16.
config = dqn.Config(controlled_vehicles=3, vehicles_count=3, lanes_count=3, duration=3,
                    num_envs=4, total_timesteps=48, buffer_size=48, learning_starts=16,
                    batch_size=8, target_update_interval=4, hidden_sizes=(16,))
runs = []
for num_devices in (1, 2):
    fns = dqn.make_train_fns(config, num_devices)
    state, run = parallel.compile_chunks(fns.init, fns.iteration, keys,
                                         dqn.RunnerState.ENV_FIELDS, num_devices, 12)
    state, metrics = run(state)
    assert len(state.replay.obs.sharding.device_set) == num_devices
    runs.append(jax.device_get((state.train_state, state.replay, metrics)))
(ts1, replay1, m1), (ts2, replay2, m2) = runs
assert ts1.gradient_steps.tolist() == ts2.gradient_steps.tolist() == [11, 11]
np.testing.assert_allclose(replay1.obs, replay2.obs, atol=1e-5)
for a, b in zip(jax.tree.leaves(ts1.params), jax.tree.leaves(ts2.params), strict=True):
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
for k in m1:
    np.testing.assert_allclose(m1[k], m2[k], rtol=1e-3, atol=1e-5, err_msg=k)
print("same updates")
"""


def _same_updates(*algos: str) -> None:
    env = {**os.environ, "XLA_FLAGS": "--xla_backend_optimization_level=0"}  # compile time
    out = subprocess.run(
        [sys.executable, "-c", SAME_UPDATES, *algos], capture_output=True, text=True,
        timeout=600, env=env,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    assert "same updates" in out.stdout


def test_two_devices_give_the_same_updates_as_one():
    """IPPO (2 seeds x 3 updates on 4 envs): parameters, observations and every metric
    equal to float rounding with the envs split over 2 host devices."""
    _same_updates("ippo")


@pytest.mark.slow  # the default suite's time budget
def test_two_devices_give_the_same_dqn_updates_as_one():
    """IDQN (2 seeds x 12 iterations): as IPPO's, the replay's observations included."""
    _same_updates("dqn")


@pytest.mark.slow  # the default suite's time budget: IPPO's code path with another critic
def test_two_devices_give_the_same_mappo_updates_as_one():
    _same_updates("mappo")


def test_bad_device_counts_fail_before_compiling():
    count = len(jax.devices())  # JAX started: use_devices keeps this process's devices
    with pytest.raises(ValueError, match="num_devices=0"):
        parallel.check_devices(4, 0)
    with pytest.raises(ValueError, match=rf"num_devices={count + 1}: .* allowed 1\.\.{count}"):
        parallel.check_devices(64, count + 1)
    with pytest.raises(ValueError, match="num_envs=3 is not divisible by num_devices=2"):
        ippo.make_train_fns(ippo.Config(**{**PPO_TINY_SETUP, "num_envs": 3}), None, 2)
    with pytest.raises(ValueError, match="num_devices must be >= 1"):
        parallel.use_devices(0, 4)


def test_default_device_count_divides_num_envs():
    count = len(jax.devices())
    for num_envs in (1, 7, 1024):
        n = parallel.use_devices(None, num_envs)
        assert 1 <= n <= count and num_envs % n == 0


def test_minibatches_must_split_every_envs_samples():
    setup = {**PPO_TINY_SETUP, "num_steps": 3, "num_minibatches": 4}  # 3 steps x 2 agents
    with pytest.raises(ValueError, match="num_minibatches=4 must divide num_steps"):
        ippo.make_train_fns(ippo.Config(**setup))


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _metrics(run_dir: Path) -> dict[str, np.ndarray]:
    with open(run_dir / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.mark.slow  # the default suite's time budget (two processes compile IPPO)
def test_two_processes_under_jax_distributed_train_as_two_devices(tmp_path):
    """Two local CPU processes (one device each, gloo all-reduce) run train_ippo.py as one
    jax.distributed job: process 0 writes the run directory, and its per-update metrics
    equal those of one process training on two devices."""
    script = [sys.executable, str(REPO / "examples" / "train_ippo.py"), "--num-envs", "4",
              "--num-steps", "4", "--total-timesteps", "48", "--updates-per-chunk", "3",
              "--eval-episodes", "2", "--controlled-vehicles", "2", "--vehicles-count", "2",
              "--duration", "5", "--hidden-sizes", "8", "--no-tensorboard",
              "--num-devices", "2"]  # fmt: skip
    env = {**os.environ, "XLA_FLAGS": "--xla_backend_optimization_level=0"}
    address = f"127.0.0.1:{_free_port()}"
    jobs = [
        subprocess.Popen(
            [
                *script,
                "--run-dir",
                str(tmp_path / "distributed"),
                "--num-processes",
                "2",
                "--process-id",
                str(i),
                "--coordinator-address",
                address,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )  # fmt: skip
        for i in (0, 1)
    ]
    outputs = [job.communicate(timeout=600)[0] for job in jobs]
    for job, output in zip(jobs, outputs, strict=True):
        assert job.returncode == 0, output[-3000:]
    assert "2 CPU device(s), 2 process(es)" in outputs[0] and "greedy" in outputs[0]
    assert "greedy" not in outputs[1]  # only process 0 reports
    one = subprocess.run([*script, "--run-dir", str(tmp_path / "one")], capture_output=True,
                         text=True, env=env, timeout=600)  # fmt: skip
    assert one.returncode == 0, one.stderr[-3000:]
    distributed, single = _metrics(tmp_path / "distributed"), _metrics(tmp_path / "one")
    assert len(single["update"]) == 3
    for k in single:
        np.testing.assert_allclose(distributed[k], single[k], rtol=1e-4, atol=1e-6, err_msg=k)


@pytest.mark.parametrize(
    "args, match",
    [
        (dict(num_processes=0), "num_processes must be >= 1"),
        (dict(num_processes=2, process_id=2, coordinator_address="h:1"), r"allowed 0\.\.1"),
        (dict(num_processes=2, process_id=0, coordinator_address="nohost"), "host:port"),
        (dict(num_processes=2, process_id=0), "coordinator_address=None"),
        (dict(num_processes=2, process_id=0, coordinator_address="h:1", num_devices=3),
         "num_devices=3 is not divisible by num_processes=2"),
    ],
)  # fmt: skip
def test_distributed_misconfiguration_fails_before_starting(args, match, monkeypatch):
    monkeypatch.delenv("JAX_COORDINATOR_ADDRESS", raising=False)
    with pytest.raises(ValueError, match=match):
        parallel.start(parallel.DeviceArgs(**args), num_envs=4)


def test_process_count_from_the_environment_must_be_an_integer(monkeypatch):
    monkeypatch.setenv("JAX_NUM_PROCESSES", "two")
    with pytest.raises(ValueError, match="JAX_NUM_PROCESSES='two' is not an integer"):
        parallel.start(parallel.DeviceArgs(), num_envs=4)
