"""Train MAPPO (shared actor, centralised critic: `algos.mappo`) on multi-agent highway-v0,
then evaluate it: the same setup, run directory, evaluation and baselines as
examples/train_ippo.py, whose options it takes.

    python examples/train_mappo.py --num-envs 1024
"""

import dataclasses
import sys
from pathlib import Path

import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_ippo import ScriptArgs, run  # noqa: E402

from algos import mappo  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Args(mappo.Config, ScriptArgs):
    """Train MAPPO on multi-agent highway, then evaluate greedy vs random/idle baselines."""


def main():
    run(tyro.cli(Args), mappo)


if __name__ == "__main__":
    main()
