"""Shipping a checkpoint: the training-only state goes, the config and the evaluations of it come along."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml

from np_throw.tools.ship_checkpoint import TRAINING_ONLY_KEYS, ship


def fake_run(tmp_path: Path) -> tuple[Path, Path]:
    """A checkpoint with every key a training run writes, and an evaluation summary of it."""
    ck = {"actor": {"w": torch.ones(2)}, "critic": {"w": torch.zeros(2)}, "vecnorm": {}, "iteration": 7,
          "frames": 448, "wall": 12.5, "config": {"env": {"sim": {"timestep": 0.002}}, "train": {"seed": 1}},
          "optim": {"state": {}}, "critic_optim": {"state": {}}, "rng": {"torch": torch.zeros(3)}}
    path = tmp_path / "run" / "best.pt"
    path.parent.mkdir()
    torch.save(ck, path)
    ev = tmp_path / "eval_s0"
    ev.mkdir()
    (ev / "summary.json").write_text(json.dumps({"success_rate": 0.5, "checkpoint": str(path), "seed": 0}))
    return path, ev


def test_ship_strips_the_training_state_and_keeps_config_and_evaluations(tmp_path: Path) -> None:
    path, ev = fake_run(tmp_path)
    paths = ship(path, [ev], tmp_path / "shipped" / "cpu_seed1")
    shipped = torch.load(paths["checkpoint"], weights_only=False)
    assert paths["checkpoint"].name == "cpu_seed1.pt" and not set(TRAINING_ONLY_KEYS) & set(shipped)
    assert torch.equal(shipped["actor"]["w"], torch.ones(2)) and shipped["iteration"] == 7
    config = yaml.safe_load(paths["config"].read_text())  # as read: a field older than the run has its old value
    assert config["env"]["sim"] == {"timestep": 0.002} and config["train"]["seed"] == 1
    record = json.loads(paths["eval"].read_text())
    assert record["frames"] == 448 and [e["success_rate"] for e in record["evaluations"]] == [0.5]


def test_ship_refuses_an_evaluation_of_another_checkpoint(tmp_path: Path) -> None:
    path, ev = fake_run(tmp_path)
    other = path.with_name("latest.pt")
    torch.save(torch.load(path, weights_only=False), other)
    with pytest.raises(ValueError, match="summary.json: evaluates .*best.pt, not .*latest.pt"):
        ship(other, [ev], tmp_path / "shipped" / "x")
    assert not (tmp_path / "shipped").exists()
    with pytest.raises(FileNotFoundError, match="no evaluation summary"):
        ship(path, [tmp_path / "nowhere"], tmp_path / "shipped" / "x")
