"""Where the training scripts' scalars go beside their CSVs: TensorBoard event files
(`algos.event_log`, no dependency) and, when asked for and installed, a Weights & Biases
run. Written on the host between jitted chunks."""

import dataclasses
import importlib.util
from pathlib import Path
from typing import Any

from algos.event_log import EventWriter


def check_wandb(wandb: bool) -> None:
    """ValueError if `wandb` is asked for and the package is missing (call it before
    compiling, so a run does not fail after minutes)."""
    if wandb and importlib.util.find_spec("wandb") is None:
        raise ValueError(
            "wandb=True needs the wandb package (pip install wandb; WANDB_MODE=offline "
            "logs without an account)"
        )


class ScalarLog:
    """TensorBoard files in `<run_dir>/tensorboard` and/or a W&B run (project
    "jaxhighway", named after the run directory, the config attached, files in
    `run_dir`); W&B reads WANDB_MODE, WANDB_PROJECT etc. from the environment."""

    def __init__(self, run_dir: Path, config: Any, tensorboard: bool, wandb: bool):
        check_wandb(wandb)
        self.events = EventWriter(run_dir / "tensorboard") if tensorboard else None
        self.run = None
        if wandb:
            import wandb as wandb_module

            settings = dataclasses.asdict(config) if dataclasses.is_dataclass(config) else config
            self.run = wandb_module.init(
                project="jaxhighway", name=run_dir.name, dir=str(run_dir), config=settings
            )

    def scalars(self, step: int, values: dict[str, float]) -> None:
        """Log `values` (tag -> number) at env step `step`."""
        if self.events:
            self.events.scalars(step, values)
        if self.run:
            self.run.log({k: float(v) for k, v in values.items()}, step=step)

    def close(self) -> None:
        if self.events:
            self.events.close()
        if self.run:
            self.run.finish()
