"""Actor / critic networks: bfloat16 inner layers (train.matmul_dtype)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from np_throw.config import ConfigError
from np_throw.modules import ConcatMLP
from np_throw.train_config import load_config

ROOT = Path(__file__).resolve().parents[1]


def test_bfloat16_inner_layers_track_float32_and_train() -> None:
    torch.manual_seed(0)
    ref = ConcatMLP(12, 3, [64, 64, 32])
    low = ConcatMLP(12, 3, [64, 64, 32], "bfloat16")
    low.load_state_dict(ref.state_dict())
    x = torch.randn(512, 12)
    y_ref, y_low = ref(x), low(x)
    assert y_low.dtype == torch.float32
    diff = (y_low - y_ref).abs().max()
    assert 0 < diff < 0.02 * y_ref.std()  # the inner layers really ran in bfloat16, and stay close
    y_low.square().mean().backward()
    grads = [p.grad for p in low.parameters()]
    assert all(g is not None and torch.isfinite(g).all() and g.abs().sum() > 0 for g in grads)
    assert all(p.dtype == torch.float32 for p in low.parameters())  # weights stay float32


def test_one_hidden_layer_has_no_inner_layer_to_lower() -> None:
    ref, low = ConcatMLP(5, 2, [16]), ConcatMLP(5, 2, [16], "bfloat16")
    low.load_state_dict(ref.state_dict())
    x = torch.randn(8, 5)
    assert torch.equal(ref(x), low(x))


def test_bad_matmul_dtype_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="matmul_dtype"):
        ConcatMLP(4, 1, [8, 8], "float16")
    with pytest.raises(ConfigError, match="train.matmul_dtype"):
        load_config(ROOT / "configs" / "tiny.yaml", ["train.matmul_dtype=half"])


def test_bfloat16_run_checkpoints_and_evaluates_with_its_numerics(tmp_path: Path) -> None:
    from np_throw.evaluate import evaluate
    from np_throw.rollout import Policy
    from np_throw.train import Trainer

    cfg = load_config(ROOT / "configs" / "tiny.yaml", ["train.matmul_dtype=bfloat16", "train.total_frames=128"])
    trainer = Trainer(cfg, tmp_path)
    trainer.run()
    assert trainer.iteration == 1
    env, actor = Policy(tmp_path / "latest.pt", matmul_dtype="bfloat16").make_env(4, seed=0)
    assert actor.module[0].module.body.low == torch.bfloat16
    _, actor = Policy(tmp_path / "latest.pt", matmul_dtype="float32").make_env(4, seed=0)
    assert actor.module[0].module.body.low is None
    a = evaluate(tmp_path / "latest.pt", num_configs=6, seed=2, batch=6, progress=False)
    b = evaluate(tmp_path / "latest.pt", num_configs=6, seed=2, batch=6, progress=False)
    assert a["mean_error_m"] == pytest.approx(b["mean_error_m"], rel=2e-3)  # rebuilt networks: last-bit differences
