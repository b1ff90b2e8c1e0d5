"""The accelerator (GPU) path of bench/env_throughput.py, checked on the CPU backend."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import accelerator  # noqa: E402


def test_accelerator_steps_cover_every_batch():
    for n, steps in accelerator.ACCELERATOR_STEPS.items():
        assert accelerator.accelerator_steps(n) == steps
    assert accelerator.accelerator_steps(2048) == accelerator.ACCELERATOR_STEPS[1024]
    assert accelerator.accelerator_steps(8) == accelerator.ACCELERATOR_STEPS[1024]
    assert accelerator.accelerator_steps(10**6) == accelerator.ACCELERATOR_STEPS[65536]


def test_memory_report_of_a_compiled_function():
    x = jnp.ones((256, 1024), jnp.float32)  # 1 MiB
    compiled = jax.jit(lambda a: jnp.cumsum(a * 2, axis=0)).lower(x).compile()
    memory = accelerator.memory_report(compiled, accelerator.tree_mib(x))
    assert memory["state_mib"] == pytest.approx(1.0)
    assert memory["argument_mib"] == pytest.approx(1.0)
    assert memory["output_mib"] == pytest.approx(1.0)
    assert memory["temp_mib"] >= 0
    # The CPU's allocator reports no peak; the table then shows temp / state only.
    assert memory["peak_mib"] is None
    assert accelerator.memory_cell(memory).count("/") == 1
    assert accelerator.memory_cell(None) == "n/a"


def test_env_throughput_on_the_accelerator_path(tmp_path):
    import env_throughput

    out = tmp_path / "gpu"
    report = env_throughput.main(
        ["--accelerator-path", "--cases", "highway-fast-v0", "--num-envs", "4", "--steps",
         "2", "--repeats", "1", "--warmup", "0", "--skip-peers", "--out", str(out)]
    )  # fmt: skip
    args = report["args"]
    assert (args["path"], args["cpu_devices"], args["chunk_envs"]) == ("accelerator", 1, 0)
    assert args["compiler_options"] is None
    (result,) = report["jaxhighway"]
    assert result["num_envs"] == 4 and result["env_steps_per_s"] > 0
    assert result["memory"]["state_mib"] > 0 and result["memory"]["temp_mib"] is not None
    text = (tmp_path / "gpu.md").read_text()
    assert "accelerator path" in text and "memory MiB" in text
