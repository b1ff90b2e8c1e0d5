"""examples/highway_study.py: its bad inputs (default), end to end on a tiny budget (slow)."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import tyro

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "examples" / "highway_study.py"
TINY = ["--points", "2", "--eval-episodes", "4",
        "--tabular-q.num-envs", "8", "--tabular-q.total-timesteps", "32",
        "--dqn-ttc.num-envs", "8", "--dqn-ttc.batch-size", "16",
        "--dqn-ttc.learning-starts", "16", "--dqn-ttc.total-timesteps", "32",
        "--dqn-ttc.hidden-sizes", "8",
        "--dqn-discrete.num-envs", "8", "--dqn-discrete.batch-size", "16",
        "--dqn-discrete.learning-starts", "16", "--dqn-discrete.total-timesteps", "32",
        "--dqn-discrete.hidden-sizes", "8",
        "--a2c.num-envs", "4", "--a2c.total-timesteps", "40",
        "--a2c.hidden-sizes", "8"]  # fmt: skip


def load_script():
    sys.path.insert(0, str(REPO / "examples"))
    spec = importlib.util.spec_from_file_location("highway_study", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["highway_study"] = module  # tyro reads the docstrings through it
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--solutions", "a2c", "a2c"], "each once"),
        (["--eval-episodes", "0"], "eval_episodes must be >= 1"),
        (["--a2c.total-timesteps", "1000"], "a2c.total_timesteps 1000 is below its 2560"),
        (["--points", "0"], "points must be >= 1"),
    ],
)
def test_bad_inputs_fail_before_compiling(flags, message):
    script = load_script()
    with pytest.raises(ValueError, match=message):
        script.check(tyro.cli(script.Args, args=flags))


@pytest.mark.slow  # compiles four learners on highway-v0 with 50 vehicles
def test_highway_study_script_smoke(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, str(SCRIPT), "--run-dir", str(run_dir), *TINY]
    env = {**os.environ, "XLA_FLAGS": "--xla_backend_optimization_level=0"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads((run_dir / "results.json").read_text())
    assert set(out["eval"]) == {"tabular_q", "dqn_ttc", "dqn_discrete", "a2c"}
    for e in out["eval"].values():
        assert e["return_ci"][0] <= e["return_mean"] <= e["return_ci"][1]
        assert 0 <= e["crash_ci"][0] <= e["crash_rate"] <= e["crash_ci"][1] <= 1
        assert 0 <= e["on_road_steps"] <= 1 and 0 <= e["off_road_rate"] <= 1
    assert (run_dir / "curves.png").stat().st_size > 10_000
    md = (run_dir / "results.md").read_text()
    assert "A2C, ContinuousAction, Kinematics" in md and "38.62 +- 21.96" in md
