"""np_throw.tools.find_throw (the batched cross-entropy search, its per-configuration mode) and
np_throw.tools.clone_throws (behaviour cloning of the searched throws)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import torch

from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.evaluate import evaluate
from np_throw.rollout import read_configs

ROOT = Path(__file__).resolve().parents[1]


def test_cem_blocks_search_independently() -> None:
    from np_throw import demos as ft

    goals = torch.tensor([[0.5, -0.5], [-0.8, 0.2], [0.0, 0.9]])  # one optimum per block, segments x joints = 1 x 2

    def score(p: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        g = goals.repeat_interleave(p.shape[0] // 3, 0)
        err = (p[:, 0] - g).norm(dim=-1)
        return -err, {"err": err}

    gen = torch.Generator().manual_seed(0)
    best, best_score, extra = ft.cem(score, blocks=3, pop=64, segments=1, iters=15, gen=gen, joints=2)
    assert best.shape == (3, 1, 2)
    assert torch.allclose(best[:, 0], goals, atol=0.1)
    assert torch.allclose(extra["err"], -best_score)


def test_cem_starts_from_the_shared_initial_profile() -> None:
    from np_throw.demos import cem

    goal = torch.tensor([[0.6, -0.6]])

    def score(p: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        return -(p[:, 0] - goal).norm(dim=-1), {}

    gen = torch.Generator().manual_seed(0)
    warm, warm_score, _ = cem(score, blocks=2, pop=8, segments=1, iters=1, gen=gen, joints=2, init=goal, init_std=0.01)
    cold, cold_score, _ = cem(score, blocks=2, pop=8, segments=1, iters=1, gen=gen, joints=2, init_std=0.01)
    assert torch.allclose(warm[:, 0], goal.expand(2, 2), atol=0.05)
    assert (warm_score > -0.05).all() and (cold_score < -0.7).all()


def script(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_per_configuration_mode_writes_an_evaluate_csv(tmp_path: Path) -> None:
    out = tmp_path / "reach.csv"
    res = script("np_throw.tools.find_throw", "--configs", "3", "--pop", "4", "--iters", "2", "--segments", "2",
                 "--timestep", "0.002", "--warm-pop", "4", "--warm-iters", "1", "--out", str(out),
                 "env.target.r=[2.5,3.5]")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "of 3 configurations" in res.stdout and "shared start: [[" in res.stdout
    table = read_configs(out)
    assert len(table) == 3 and table["r_t"].between(2.5, 3.5).all()
    assert {"search_error", "search_success", "search_cross_x", "search_max_ee_speed"} <= set(table.columns)
    assert (table["search_error"] > 0).all()
    profile = table[[f"seg{k}_j{j}" for k in range(2) for j in range(3)]].to_numpy()
    assert profile.shape == (3, 6) and abs(profile).max() <= 1.0
    assert pd.api.types.is_bool_dtype(table["search_success"])


def tiny_search(out: Path, configs: int, *args: str) -> pd.DataFrame:
    """A one-generation search of 4 two-segment profiles per configuration, written to ``out``."""
    res = script("np_throw.tools.find_throw", "--configs", str(configs), "--pop", "4", "--iters", "1",
                 "--segments", "2", *args, "--out", str(out))
    assert res.returncode == 0, res.stderr[-3000:]
    return pd.read_csv(out)


def test_clone_fits_the_demonstrations_and_writes_an_evaluable_checkpoint(tmp_path: Path) -> None:
    demos = tmp_path / "demos.csv"
    table = tiny_search(demos, 2, "--timestep", "0.002")
    table["search_success"] = True  # clone them whatever the tiny search found
    table.to_csv(demos, index=False)
    out = tmp_path / "cloned.pt"
    res = script("np_throw.tools.clone_throws", "--checkpoint", SHIPPED_POLICY, "--demos", str(demos),
                 "--out", str(out), "--epochs", "20", "--lr", "1e-3", "--keep-envs", "4")
    assert res.returncode == 0, res.stderr[-3000:]
    errors = [float(line.split("demo action error ")[1].split(",")[0]) for line in res.stdout.splitlines()
              if line.startswith("epoch")]
    assert errors[-1] < errors[0]
    summary = evaluate(out, num_configs=4, seed=0, batch=4, progress=False)
    assert summary["num_configs"] == 4
    table["search_success"] = False
    table.to_csv(demos, index=False)
    res = script("np_throw.tools.clone_throws", "--checkpoint", SHIPPED_POLICY, "--demos", str(demos),
                 "--out", str(out))
    assert res.returncode != 0 and "no successful demonstration" in res.stderr


def test_training_from_demonstrations_clones_them_then_imitates_with_a_decaying_weight(tmp_path: Path) -> None:
    demos = tmp_path / "demos.csv"
    table = tiny_search(demos, 3, "--config", "tiny")
    table["search_success"] = [True, True, False]  # imitate two of them whatever the tiny search found
    table.loc[2, "search_error"] = 1.0  # and not the third (a near miss, within train.demos.max_error, would be)
    table.to_csv(demos, index=False)
    run = tmp_path / "run"
    res = script("np_throw.train", "--config", "tiny", "--run-dir", str(run), f"train.demos.file={demos}",
                 "train.demos.decay_frames=200", "train.demos.batch=16", "train.total_frames=384")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "demonstrations: 2 of 3 configurations solved" in res.stdout
    line = next(x for x in res.stdout.splitlines() if x.startswith("behaviour cloning"))
    before, after = (float(v) for v in line.split("error ")[1].split(" (")[0].split(" -> "))
    assert after < 0.5 * before
    progress = pd.read_csv(run / "progress.csv")
    assert progress["imitation_weight"].tolist() == [1.0, 1.0 - 128 / 200, 0.0]
    assert progress["imitation_mse"].iloc[:2].notna().all() and progress["imitation_mse"].iloc[2:].isna().all()
    assert pd.read_csv(run / "demos.csv")["search_success"].tolist() == [True, True, False]
    res = script("np_throw.train", "--resume", "--run-dir", str(run), "train.total_frames=512")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "demonstrations: 2 of 3" in res.stdout and "behaviour cloning" not in res.stdout  # cloned once
