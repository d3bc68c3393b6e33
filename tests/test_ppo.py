"""PPO mechanics: the collector and the loss score the same Gaussian, the adaptive lr reads the
exact KL (which falls to 0 and lets the lr rise), the critic learns normalized returns with its
own optimizer, and the logged entropy is the Gaussian's."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from np_throw.modules import value_norm_of
from np_throw.ppo_loss import bounds_loss, gaussian_entropy, gaussian_kl
from np_throw.train import Trainer
from np_throw.train_config import load_config

ROOT = Path(__file__).resolve().parents[1]


def collect(trainer: Trainer):
    t = trainer.cfg.train
    collector = trainer.collector(t.num_envs * t.horizon)
    td = next(iter(collector)).reshape(t.num_envs, -1)
    collector.shutdown()
    return td


@pytest.mark.parametrize("bias", [0.0, 3.0])
def test_collector_and_loss_score_the_same_gaussian(tmp_path: Path, bias: float) -> None:
    """An unchanged policy has a KL below 1e-5 between collector and loss in float32, also with
    most actions beyond the bounds (the env clips them; the stored sample is the Gaussian's)."""
    trainer = Trainer(load_config("tiny", ["train.matmul_dtype=float32"]), tmp_path)
    with torch.no_grad():
        trainer.actor.module[0].module.body.mlp[-1].bias.fill_(bias)
        td = collect(trainer)
        if bias:
            assert (td["action"].abs() > 1).float().mean() > 0.5
        trainer.gae(td)
        out = trainer.loss(td.reshape(-1))
    assert abs(float(out["kl_approx"])) < 1e-5 and float(out["kl_exact"]) < 1e-5
    assert (float(out["loss_bounds"]) > 0) == (bias > 0)  # means beyond +-1.1 are penalized


def test_exact_kl_and_entropy_are_the_closed_forms() -> None:
    loc0, s0 = torch.tensor([[0.0, 1.0]]), torch.tensor([[1.0, 0.5]])
    loc1, s1 = torch.tensor([[0.5, 1.0]]), torch.tensor([[1.0, 1.0]])
    expect = 0.125 + (math.log(2.0) + 0.25 / 2 - 0.5)
    assert float(gaussian_kl(loc0, s0, loc1, s1)) == pytest.approx(expect)
    assert float(gaussian_kl(loc0, s0, loc0, s0)) == 0.0
    assert float(gaussian_entropy(torch.ones(1, 3))) == pytest.approx(1.5 * math.log(2 * math.pi * math.e))
    assert float(bounds_loss(torch.tensor([[1.6, -1.1, 0.0]]), 1.1)) == pytest.approx(0.25)


def test_the_adaptive_lr_rises_when_updates_are_small_and_the_critic_keeps_its_own(tmp_path: Path) -> None:
    cfg = load_config("tiny", ["train.lr=1e-6", "train.lr_min=1e-7", "train.critic_lr=3e-4"])
    trainer = Trainer(cfg, tmp_path)
    assert trainer.critic_optim is not None
    logs = trainer.update(collect(trainer))
    assert logs["kl"] < 0.5 * cfg.train.kl_target
    assert trainer.lr == pytest.approx(1e-6 * 1.5 ** cfg.train.epochs)  # one rise per epoch
    assert trainer.optim.param_groups[0]["lr"] == pytest.approx(trainer.lr)
    assert trainer.critic_optim.param_groups[0]["lr"] == 3e-4  # the critic's rate is its own
    actor_ids = {id(p) for p in trainer.actor.parameters()}
    assert not actor_ids & {id(p) for g in trainer.critic_optim.param_groups for p in g["params"]}
    # the logged entropy is the Gaussian's: 3 joints at the initial std
    std = trainer.cfg.train.init_log_std
    assert logs["entropy"] == pytest.approx(3 * (0.5 * math.log(2 * math.pi * math.e) + std), abs=1e-3)


def test_the_linear_lr_decays_over_the_nearer_budget(tmp_path: Path) -> None:
    """lr_schedule linear: lr at the start, lr_end at the end of total_frames or of
    max_wall_time_s, whichever comes first; the update sets it and leaves it whatever the KL."""
    from np_throw.train import linear_lr

    cfg = load_config("tiny", ["train.lr_schedule=linear", "train.lr=1e-3", "train.lr_end=1e-4",
                               "train.total_frames=1000", "train.max_wall_time_s=100"])
    t = cfg.train
    assert linear_lr(t, 0, 0.0) == pytest.approx(1e-3)
    assert linear_lr(t, 500, 10.0) == pytest.approx(5.5e-4)  # frames are the nearer budget
    assert linear_lr(t, 100, 75.0) == pytest.approx(3.25e-4)  # the wall clock is
    assert linear_lr(t, 2000, 0.0) == pytest.approx(1e-4)  # past the end: lr_end
    trainer = Trainer(cfg, tmp_path)
    trainer.frames, trainer.wall = 500, 0.0
    trainer.update(collect(trainer))
    assert trainer.lr == pytest.approx(5.5e-4)
    assert trainer.optim.param_groups[0]["lr"] == pytest.approx(5.5e-4)
    with pytest.raises(Exception, match="train.lr_end"):
        load_config("tiny", ["train.lr_schedule=linear", "train.lr_end=1e-2"])


def test_the_critic_learns_normalized_returns(tmp_path: Path) -> None:
    trainer = Trainer(load_config("tiny", ["env.reward.crossing=300"]), tmp_path)
    td = collect(trainer)
    trainer.update(td)
    norm = value_norm_of(trainer.critic)
    target = td["value_target"]
    assert float(norm.mean) == pytest.approx(float(target.mean()), rel=1e-4)
    assert float(norm.std) == pytest.approx(float(target.std(correction=0)), rel=1e-3)
    with torch.no_grad():  # its output is in return units: the network's raw output scaled back
        v = trainer.critic(td.reshape(-1).select(*trainer.critic.in_keys).copy())["state_value"]
        raw = trainer.critic.module.net(*[td.reshape(-1).get(k) for k in trainer.critic.in_keys])
    torch.testing.assert_close(v, raw * norm.std + norm.mean)
