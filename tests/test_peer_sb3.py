"""The SB3 peer: trains on the gymnasium vector env, stops at its wall budget, resumes, and
evaluates on the configurations ``evaluate`` uses for the same seed."""

from __future__ import annotations

import json

import pandas as pd
import pytest

pytest.importorskip("stable_baselines3")

from np_throw.envs import make_env  # noqa: E402
from np_throw.rollout import CONFIG_COLUMNS, configs_of  # noqa: E402
from np_throw.tools import peer_sb3  # noqa: E402

TINY = ["train.num_envs=8", "train.horizon=8", "train.minibatch_size=32", "train.epochs=1",
        "train.actor_hidden=[16]", "train.critic_hidden=[16]", "env.task.horizon=8"]


def test_train_resume_and_evaluate(tmp_path):
    run = tmp_path / "sb3"
    peer_sb3.main(["--config", "cpu", "--run-dir", str(run), "--eval-configs", "6", "--eval-seeds", "3",
                   *TINY, "train.max_wall_time_s=3"])
    state = json.loads((run / "state.json").read_text())
    progress = pd.read_csv(run / "progress.csv")
    assert state["frames"] >= 64 and state["wall_time_s"] >= 3  # at least one rollout, then the budget
    assert progress["frames"].is_monotonic_increasing and (progress["fps"] > 0).all()
    summary = json.loads((run / "eval_seed3" / "summary.json").read_text())
    assert summary["num_configs"] == 6 and 0.0 <= summary["success_rate"] <= 1.0
    episodes = pd.read_csv(run / "eval_seed3" / "episodes.csv")
    env = make_env("cpu", num_envs=6, seed=3, normalize=False, overrides=["env.sim.timestep=0.001"])
    env.reset()
    expected = pd.DataFrame({k: v.numpy() for k, v in configs_of(env.base_env).items()})
    pd.testing.assert_frame_equal(episodes[CONFIG_COLUMNS], expected[CONFIG_COLUMNS], check_dtype=False, atol=1e-6)

    peer_sb3.main(["--run-dir", str(run), "--resume", "--eval-configs", "2", "train.max_wall_time_s=5"])
    resumed = json.loads((run / "state.json").read_text())
    assert resumed["frames"] > state["frames"] and resumed["wall_time_s"] >= 5
    with pytest.raises(ValueError, match="already holds a run"):
        peer_sb3.main(["--config", "cpu", "--run-dir", str(run)])
    with pytest.raises(FileNotFoundError, match="no SB3 peer run"):
        peer_sb3.main(["--run-dir", str(tmp_path / "none"), "--eval-only"])
