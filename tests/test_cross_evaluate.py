"""examples/cross_evaluate.py end to end on a tiny configuration."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


# The default suite's time budget: its pieces (IPPO, metrics, evaluation, highway-env
# rollouts) are tested there; the script end to end runs with -m slow.
@pytest.mark.slow
def test_cross_evaluate_script_smoke(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "examples" / "cross_evaluate.py"), "--run-dir",
           str(run_dir), "--num-envs", "4", "--num-steps", "4", "--total-timesteps", "32",
           "--num-minibatches", "2", "--eval-episodes", "3", "--vehicles-count", "3",
           "--duration", "3", "--hidden-sizes", "8", "--highway-env-episodes", "1"]  # fmt: skip
    env = {**os.environ, "XLA_FLAGS": "--xla_backend_optimization_level=0"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads((run_dir / "cross_evaluation.json").read_text())
    models = out["models"]
    assert len(models) == 5
    for key in ("completion_rate", "collision_rate", "mean_speed"):
        grid = np.array(out["results"][key])
        assert grid.shape == (5, 5) and np.isfinite(grid).all(), key
    assert np.array(out["results"]["acceleration_histogram"]).shape == (5, 5, 4)
    assert set(out["highway_env"]) == set(models[:4])
    assert (run_dir / "heatmaps.png").stat().st_size > 10_000
    assert "**completion rate**" in (run_dir / "tables.md").read_text()
