"""bench/core_scaling.py: its bad inputs (default) and a tiny run end to end (slow)."""

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import core_scaling  # noqa: E402


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--cases", "merge-v9"], "unknown --cases"),
        (["--num-envs", "0"], "--num-envs"),
        (["--chunk-envs", "-1"], "--chunk-envs"),
    ],
)
def test_bad_inputs(argv, message, capsys):
    with pytest.raises(SystemExit):
        core_scaling.parse_args(argv)
    assert message in capsys.readouterr().err


@pytest.mark.slow  # three processes compile an env
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs 2 cores")
def test_tiny_run_end_to_end(tmp_path):
    out = tmp_path / "scaling"
    (result,) = core_scaling.main(["--cases", "highway-fast-v0", "--num-envs", "4", "--steps",
                                   "2", "--repeats", "1", "--out", str(out)])  # fmt: skip
    assert result["alone_env_steps_per_s"] > 0 and len(result["together_env_steps_per_s"]) >= 2
    assert result["scaling"] == pytest.approx(
        result["together_sum"] / result["alone_env_steps_per_s"]
    )
    assert "| highway-fast-v0 | 4 |" in (tmp_path / "scaling.md").read_text()
