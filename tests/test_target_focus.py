"""Failure-weighted target sampling (train.target_focus): the bins' rates, the draw, the env hook
and the trainer's checkpoint."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from np_throw.config import ConfigError
from np_throw.envs.target_focus import TargetFocus

ROOT = Path(__file__).resolve().parents[1]


def focus(share: float = 1.0) -> TargetFocus:
    return TargetFocus([1.5, 3.5], [0.0, 2.0], [4, 4], share=share, window=100)


def test_failing_bin_draws_the_focused_targets() -> None:
    f = focus()
    gen = torch.Generator().manual_seed(0)
    targets = f.sample(4096, gen)
    assert float(targets[:, 0].min()) >= 1.5 and float(targets[:, 0].max()) <= 3.5
    # every bin succeeds but the far, high corner (r in [3, 3.5], z in [1.5, 2])
    far_high = (targets[:, 0] >= 3.0) & (targets[:, 1] >= 1.5)
    f.update(targets, ~far_high)
    assert f.bin_of(torch.tensor([[3.4, 1.9]])).item() == 15 and f.bin_of(torch.tensor([[1.6, 0.1]])).item() == 0
    assert f.weights()[15] == pytest.approx(1.0) and float(f.weights()[:15].sum()) == pytest.approx(0.0)
    again = f.sample(1000, gen)
    assert bool(((again[:, 0] >= 3.0) & (again[:, 1] >= 1.5)).all())


def test_share_keeps_the_rest_uniform_and_rates_follow_a_window() -> None:
    f = focus(share=0.5)
    corner = torch.tensor([[3.4, 1.9]]).expand(50, 2)
    f.update(corner, torch.zeros(50, dtype=torch.bool))  # the first episodes set the rate
    f.update(torch.tensor([[1.6, 0.1]]).expand(10, 2), torch.ones(10, dtype=torch.bool))
    assert f.success[15] == 0.0 and f.success[0] == 1.0
    for _ in range(4):  # 200 more successes: the window (100 episodes) forgets the first 50 failures
        f.update(corner, torch.ones(50, dtype=torch.bool))
    assert f.success[15] > 0.8
    f.success[:] = 1.0
    f.success[15] = 0.0
    t = f.sample(20000, torch.Generator().manual_seed(1))
    in_corner = float(((t[:, 0] >= 3.0) & (t[:, 1] >= 1.5)).double().mean())
    assert in_corner == pytest.approx(0.5 + 0.5 / 16, abs=0.02)  # half focused, half uniform


def test_env_draws_from_the_focus_and_counts_its_episodes() -> None:
    from np_throw.envs import make_env

    env = make_env(num_envs=8, normalize=False, overrides=["env.task.horizon=4"])
    f = focus()
    f.success[:] = 1.0
    f.success[0] = 0.0  # only r in [1.5, 2], z in [0, 0.5] fails
    env.base_env.set_target_focus(f)
    target = env.reset()["policy", "target"]
    assert bool((target[:, 0] <= 2.0).all() and (target[:, 1] <= 0.5).all())
    staged = torch.tensor([3.0, 1.0])
    env.base_env.stage_reset(target=staged)
    assert torch.allclose(env.reset()["policy", "target"], staged.float().expand(8, 2))  # staged ones win
    seen = float(f.seen.sum())
    env.rollout(4, break_when_any_done=False)  # random jerk for 4 steps: every episode times out, a miss
    assert float(f.seen.sum()) >= seen + 8 and float(f.success[0]) == 0.0


def test_trainer_keeps_the_focus_across_a_resume(tmp_path: Path) -> None:
    from np_throw.train import Trainer
    from np_throw.train_config import load_config

    cfg = load_config(ROOT / "configs" / "tiny.yaml", ["train.target_focus=0.5", "train.total_frames=384"])
    trainer = Trainer(cfg, tmp_path)
    trainer.run()
    rates = trainer.env.base_env.target_focus.state_dict()
    assert float(rates["seen"].sum()) > 0
    again = Trainer(cfg, tmp_path)
    again.load(tmp_path / "latest.pt")
    assert torch.equal(again.env.base_env.target_focus.success, rates["success"])
    with pytest.raises(ConfigError, match="train.target_focus"):
        load_config(ROOT / "configs" / "tiny.yaml", ["train.target_focus=1.5"])
    with pytest.raises(ConfigError, match="train.target_focus"):
        load_config(ROOT / "configs" / "tiny.yaml", ["train.target_focus=0.5", "train.curriculum=configs/easy.yaml"])
