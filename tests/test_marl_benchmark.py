"""examples/marl_benchmark.py: end to end on a tiny configuration, and its bad inputs."""

import csv
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tyro

from algos import evaluation, ippo

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "examples" / "marl_benchmark.py"
TINY = ["--total-timesteps", "128", "--num-seeds", "3", "--points", "2", "--eval-episodes", "3",
        "--duration", "4", "--vehicles-count", "3", "--mappo.num-envs", "8",
        "--mappo.num-steps", "4", "--mappo.num-minibatches", "2", "--mappo.hidden-sizes", "8",
        "--idqn.num-envs", "8", "--idqn.batch-size", "16", "--idqn.learning-starts", "32",
        "--idqn.buffer-size", "128", "--idqn.hidden-sizes", "8"]  # fmt: skip


def load_script():
    spec = importlib.util.spec_from_file_location("marl_benchmark", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["marl_benchmark"] = module  # tyro reads the docstrings through it
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow  # the default suite's time budget: compiles IDQN and MAPPO
def test_marl_benchmark_script_smoke(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, str(SCRIPT), "--run-dir", str(run_dir), "--algos", "idqn", "mappo",
           "--highway-env-episodes", "1", *TINY]  # fmt: skip
    env = {**os.environ, "XLA_FLAGS": "--xla_backend_optimization_level=0"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(run_dir / "curves.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 3 * 2  # algos x seeds x points
    assert {r["algo"] for r in rows} == {"idqn", "mappo"}
    assert all(np.isfinite(float(r["episode_return"])) for r in rows)
    out = json.loads((run_dir / "results.json").read_text())
    for name in ("idqn", "mappo"):
        e = out["eval"][name]
        assert len(e["per_seed"]["return"]) == 3
        mean, lo, hi = e["return"]
        assert lo <= mean <= hi and mean == pytest.approx(np.mean(e["per_seed"]["return"]))
        assert 0 <= e["crash_rate"][1] <= e["crash_rate"][2] <= 1
        assert e["highway_env"]["episodes"] == 1
        assert out["train"][name]["env_steps"] == 3 * 128
        # each algorithm's checkpoint reloads (examples/evaluate.py)
        config, params = evaluation.load_checkpoint(run_dir / name)
        assert config.num_seeds == 3
    assert (run_dir / "curves.png").stat().st_size > 10_000
    md = (run_dir / "results.md").read_text()
    assert "| IDQN |" in md and "| MAPPO |" in md and "idle policy" in md


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--num-seeds", "0"], "num_seeds must be >= 1"),
        (["--algos", "ippo", "ippo"], "each once"),
        (["--total-timesteps", "100"], "total_timesteps 100 is below"),
        (["--highway-env-episodes", "-1"], "highway_env_episodes must be >= 0"),
    ],
)
def test_bad_inputs_fail_before_compiling(flags, message):
    script = load_script()
    args = tyro.cli(script.Args, args=flags)
    with pytest.raises(ValueError, match=message):
        script.check(args)


def test_highway_env_config_refuses_what_highway_env_lacks():
    config = ippo.Config(traffic="mixture")
    with pytest.raises(ValueError, match="no traffic mixture"):
        evaluation.highway_env_config(config)
    with pytest.raises(ValueError, match="multi_agent_termination"):
        evaluation.highway_env_config(ippo.Config(multi_agent_termination="any"))
    cfg = evaluation.highway_env_config(ippo.Config())
    assert "multi_agent_termination" not in cfg and cfg["controlled_vehicles"] == 3
