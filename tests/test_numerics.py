"""train.matmul_dtype: auto picks the faster numerics on this machine, a slow explicit bfloat16 is
warned about, and a policy evaluates the same in both dtypes within a stated tolerance."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import torch

from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.config import ConfigError
from np_throw.evaluate import evaluate
from np_throw.numerics import FAST_RATIO, MIN_WORK_S, Numerics, probe, resolve
from np_throw.train_config import load_config

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / SHIPPED_POLICY


def test_auto_picks_the_faster_dtype_of_the_probe(monkeypatch: pytest.MonkeyPatch) -> None:
    seconds = probe([64, 64, 32], batch=256, repeats=1)
    assert set(seconds) == {"float32", "bfloat16"} and all(v > 0 for v in seconds.values())
    n = resolve("auto", [64, 64, 32], 256)
    assert n.chosen in ("float32", "bfloat16") and n.seconds and "avx2" in n.features
    fast = n.seconds["float32"] >= MIN_WORK_S and n.seconds["bfloat16"] < FAST_RATIO * n.seconds["float32"]
    assert n.chosen == ("bfloat16" if fast else "float32")
    # networks whose pass takes microseconds stay in float32 whatever the noise says (the probe's
    # figures fixed here: a loaded machine can stretch a tiny pass past MIN_WORK_S)
    import np_throw.numerics as numerics

    monkeypatch.setattr(numerics, "probe", lambda *a, **k: {"float32": 0.5 * MIN_WORK_S, "bfloat16": 0.1 * MIN_WORK_S})
    assert resolve("auto", [32, 32], 64).chosen == "float32"
    monkeypatch.setattr(numerics, "probe", lambda *a, **k: {"float32": 2 * MIN_WORK_S, "bfloat16": 0.1 * MIN_WORK_S})
    assert resolve("auto", [32, 32], 64).chosen == "bfloat16"
    assert resolve("float32", [64, 64, 32], 256).seconds == {}  # nothing to measure
    assert "matmul_dtype auto ->" in n.line()


def test_a_slow_explicit_bfloat16_is_warned_about_with_the_ratio() -> None:
    slow = Numerics("bfloat16", "bfloat16", {"float32": 0.01, "bfloat16": 0.2})
    assert "20.0x slower" in slow.warning()
    assert Numerics("bfloat16", "bfloat16", {"float32": 0.01, "bfloat16": 0.011}).warning() is None
    assert Numerics("auto", "float32", {"float32": 0.01, "bfloat16": 0.2}).warning() is None


def test_auto_is_the_default_and_other_values_are_refused() -> None:
    for name in ("paper", "cpu", "easy", "tiny"):
        assert load_config(name).train.matmul_dtype == "auto"
    with pytest.raises(ConfigError, match="train.matmul_dtype"):
        load_config(None, ["train.matmul_dtype=half"])


def test_the_run_records_its_numerics(tmp_path: Path) -> None:
    from np_throw.train import Trainer, resume_trainer, write_config

    trainer = Trainer(load_config("tiny"), tmp_path)
    write_config(trainer)
    saved = pd.read_json(tmp_path / "numerics.json", typ="series")
    assert saved["requested"] == "auto" and saved["chosen"] == trainer.numerics.chosen
    assert trainer.state()["numerics"]["chosen"] == trainer.numerics.chosen
    ck = trainer.state()
    ck["numerics"]["chosen"] = "bfloat16"  # as if picked on a machine with bfloat16 units
    torch.save(ck, tmp_path / "latest.pt")
    assert resume_trainer(tmp_path).numerics.chosen == "bfloat16"  # a resumed run keeps its numerics


def test_a_policy_evaluates_the_same_in_both_dtypes(tmp_path: Path) -> None:
    """The shipped policy on 256 configurations, deterministic: float32 and bfloat16 inner layers
    agree within 3 points of success, 5 cm of mean error and 3 % of episodes changing outcome
    (the earlier bfloat16-trained policy: 93.3 / 93.0 % on 1024, 0.9 % changing, at the basket's rim)."""
    runs = {dt: evaluate(CHECKPOINT, num_configs=256, seed=11, batch=256, progress=False, matmul_dtype=dt,
                         out=tmp_path / dt) for dt in ("float32", "bfloat16")}
    assert runs["float32"]["matmul_dtype"] == "float32" and runs["bfloat16"]["matmul_dtype"] == "bfloat16"
    assert abs(runs["float32"]["success_rate"] - runs["bfloat16"]["success_rate"]) <= 0.03
    assert abs(runs["float32"]["mean_error_m"] - runs["bfloat16"]["mean_error_m"]) <= 0.05
    a, b = (pd.read_csv(tmp_path / dt / "episodes.csv") for dt in ("float32", "bfloat16"))
    assert (a[["r_t", "z_t", "mass"]].to_numpy() == b[["r_t", "z_t", "mass"]].to_numpy()).all()  # the same draws
    assert (a["success"] != b["success"]).mean() <= 0.03
