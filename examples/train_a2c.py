"""Train A2C (`algos.a2c`: a Gaussian policy on ContinuousAction by default) on
multi-agent highway-v0, then evaluate it: the same setup, run directory, evaluation and
baselines as examples/train_ippo.py, whose options it takes.

    python examples/train_a2c.py --num-envs 1024
"""

import dataclasses
import sys
from pathlib import Path

import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_ippo import ScriptArgs, run  # noqa: E402

from algos import a2c  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Args(a2c.Config, ScriptArgs):
    """Train A2C on multi-agent highway, then evaluate greedy vs random/idle baselines."""


def main():
    run(tyro.cli(Args), a2c)


if __name__ == "__main__":
    main()
