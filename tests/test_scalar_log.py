"""Tests of algos/scalar_log.py: TensorBoard files and the W&B run get the same scalars;
asking for W&B without the package fails before training."""

import dataclasses
import importlib.util
import sys
import types

import pytest

from algos import scalar_log
from algos.event_log import read_scalars


@dataclasses.dataclass(frozen=True)
class _Config:
    lr: float = 1e-3


def test_tensorboard_only_writes_event_files(tmp_path):
    log = scalar_log.ScalarLog(tmp_path, _Config(), tensorboard=True, wandb=False)
    log.scalars(7, {"train/return": 1.5})
    log.close()
    (events,) = (tmp_path / "tensorboard").glob("events.out.tfevents.*")
    assert [(s, t, v) for s, t, v in read_scalars(events)] == [(7, "train/return", 1.5)]


def test_wandb_without_the_package_fails_first(monkeypatch, tmp_path):
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ValueError, match="pip install wandb"):
        scalar_log.check_wandb(True)
    with pytest.raises(ValueError, match="pip install wandb"):
        scalar_log.ScalarLog(tmp_path, _Config(), tensorboard=False, wandb=True)
    scalar_log.check_wandb(False)  # not asked for: nothing to check


def test_wandb_run_gets_the_config_and_every_scalar_at_its_step(monkeypatch, tmp_path):
    calls = []

    class Run:
        def log(self, values, step):
            calls.append(("log", values, step))

        def finish(self):
            calls.append(("finish",))

    def init(**kwargs):
        calls.append(("init", kwargs))
        return Run()

    monkeypatch.setitem(sys.modules, "wandb", types.SimpleNamespace(init=init))
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: object())
    log = scalar_log.ScalarLog(tmp_path / "run_1", _Config(), tensorboard=False, wandb=True)
    log.scalars(3, {"train/return": 2.0, "train/crash_rate": 0.25})
    log.close()
    init_call, log_call, finish_call = calls
    assert init_call[1]["config"] == {"lr": 1e-3} and init_call[1]["name"] == "run_1"
    assert log_call == ("log", {"train/return": 2.0, "train/crash_rate": 0.25}, 3)
    assert finish_call == ("finish",)
    assert not (tmp_path / "run_1" / "tensorboard").exists()
