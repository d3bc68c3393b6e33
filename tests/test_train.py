"""Training and evaluation end to end on a tiny config (subprocesses, as a user runs them)."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
import yaml

from np_throw.evaluate import evaluate
from np_throw.train import PROGRESS_COLUMNS

REPEAT_REL = 2e-3  # how closely a policy rebuilt from its checkpoint repeats an evaluation's mean error

ROOT = Path(__file__).resolve().parents[1]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("runs") / "tiny"
    res = run("np_throw.train", "--config", "configs/tiny.yaml", "--run-dir", str(run_dir))
    assert res.returncode == 0, res.stderr[-3000:]
    return run_dir


def test_two_iterations_write_progress_and_checkpoints(tiny_run: Path) -> None:
    df = pd.read_csv(tiny_run / "progress.csv")
    assert list(df.columns) == PROGRESS_COLUMNS
    assert df["iteration"].tolist() == [1, 2]
    assert df["frames"].tolist() == [128, 256]
    assert (df["frames_per_s"] > 0).all() and df["lr"].notna().all()
    assert (tiny_run / "latest.pt").is_file() and (tiny_run / "config.yaml").is_file()
    # the policy's entropy is the Gaussian's, from its std (the exploration): A (log(2 pi e) / 2 + log std)
    n_act = len(yaml.safe_load((tiny_run / "config.yaml").read_text())["env"]["robot"]["active_joints"])
    expect = n_act * (0.5 * math.log(2 * math.pi * math.e) + np.log(df["action_std"]))
    assert (df["entropy"] - expect).abs().max() < 0.05, (df["entropy"].tolist(), expect.tolist())


def test_resume_continues_without_losing_iterations(tiny_run: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "tiny"
    shutil.copytree(tiny_run, copy)
    res = run("np_throw.train", "--run-dir", str(copy), "--resume", "train.total_frames=512")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "resumed at iteration 2" in res.stdout
    df = pd.read_csv(copy / "progress.csv")
    assert df["iteration"].tolist() == [1, 2, 3, 4]
    assert df["frames"].tolist() == [128, 256, 384, 512]


def test_new_run_refuses_to_overwrite(tiny_run: Path) -> None:
    res = run("np_throw.train", "--config", "configs/tiny.yaml", "--run-dir", str(tiny_run))
    assert res.returncode != 0 and "already holds a run" in res.stderr


def test_evaluate_round_trip(tiny_run: Path, tmp_path: Path) -> None:
    """Same numbers from the command line and from a reload in this process."""
    out = tmp_path / "eval"
    res = run("np_throw.evaluate", "--checkpoint", str(tiny_run / "latest.pt"), "--num-configs", "12",
              "--seed", "3", "--out", str(out), "--batch", "8")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "success rate" in res.stdout
    summary = json.loads((out / "summary.json").read_text())
    for key in ("success_rate", "num_configs", "mean_error_m", "mean_max_ee_speed", "mean_release_time_s"):
        assert key in summary
    assert summary["num_configs"] == 12 and "by distance" in res.stdout
    assert sum(b["num_configs"] for b in summary["bands"]["distance_m"]) == 12
    episodes = pd.read_csv(out / "episodes.csv")
    assert len(episodes) == 12 and {"mass", "mu_k", "r_t", "success", "error"} <= set(episodes.columns)
    again = evaluate(tiny_run / "latest.pt", num_configs=12, seed=3, batch=8, progress=False)
    assert again["mean_error_m"] == pytest.approx(summary["mean_error_m"], rel=REPEAT_REL)
    assert again["mean_max_ee_speed"] == pytest.approx(summary["mean_max_ee_speed"], rel=REPEAT_REL)


def test_evaluate_on_a_configs_csv(tiny_run: Path, tmp_path: Path) -> None:
    rows = pd.DataFrame({"q1": [-0.785, -0.5], "q2": [1.571, 1.0], "q3": [-0.785, -0.5], "r_t": [2.0, 2.5],
                         "z_t": [0.5, 1.0], "mass": [0.5, 0.3], "width": [0.1, 0.08], "height": [0.1, 0.2],
                         "mu_s": [0.6, 0.5], "mu_k": [0.5, 0.4]})
    path = tmp_path / "configs.csv"
    rows.to_csv(path, index=False)
    s = evaluate(tiny_run / "latest.pt", configs=path, out=tmp_path / "e", progress=False)
    ep = pd.read_csv(tmp_path / "e" / "episodes.csv")
    assert s["num_configs"] == 2
    assert ep["r_t"].round(3).tolist() == [2.0, 2.5] and ep["mass"].round(3).tolist() == [0.5, 0.3]
    bad = rows.drop(columns=["mu_k"])
    bad.to_csv(path, index=False)
    with pytest.raises(ValueError, match="mu_k"):
        evaluate(tiny_run / "latest.pt", configs=path, progress=False)


def test_band_success_splits_the_target_ranges_in_four() -> None:
    """summary.json["bands"]: success per quarter of env.target.r and env.target.z (the last band
    closed, a band without configurations NaN)."""
    from np_throw.envs.config import EnvConfig
    from np_throw.evaluate import band_line, band_success

    df = pd.DataFrame({"r_t": [1.5, 1.99, 2.0, 3.5, 3.2], "z_t": [0.0, 0.1, 0.6, 2.0, 1.6],
                       "success": [True, False, True, True, False]})
    b = band_success(df, EnvConfig())  # r 1.5-3.5, z 0-2
    assert [r["range"] for r in b["distance_m"]] == [[1.5, 2.0], [2.0, 2.5], [2.5, 3.0], [3.0, 3.5]]
    assert [r["num_configs"] for r in b["distance_m"]] == [2, 1, 0, 2]
    assert [r["num_configs"] for r in b["elevation_m"]] == [2, 1, 0, 2]
    rates = [r["success_rate"] for r in b["distance_m"]]
    assert rates[0] == 0.5 and rates[1] == 1.0 and np.isnan(rates[2]) and rates[3] == 0.5
    assert band_line(b).startswith("by distance: 1.5-2 m 50.0 %, 2-2.5 m 100.0 %")


def test_bad_checkpoint_path_is_a_clear_error(tmp_path: Path) -> None:
    res = run("np_throw.evaluate", "--checkpoint", str(tmp_path / "missing.pt"))
    assert res.returncode != 0 and "checkpoint not found" in res.stderr


def test_plot_writes_learning_curves(tiny_run: Path, tmp_path: Path) -> None:
    res = run("np_throw.plot", str(tiny_run), "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr[-2000:]
    png = tmp_path / "learning_curves.png"
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG"


def test_plot_reference_lines_only_when_asked(tiny_run: Path) -> None:
    import matplotlib.pyplot as plt

    from np_throw.plot import CPU_GOAL, PAPER, draw_runs

    def labels(fig) -> list[str]:
        out = [label for ax in fig.axes for label in ax.get_legend_handles_labels()[1]]
        plt.close(fig)
        return out

    assert not [lab for lab in labels(draw_runs([tiny_run])) if "paper" in lab or "goal" in lab]
    fig = draw_runs([tiny_run], reference=True)
    ys = {round(y, 6) for ax in fig.axes[:2] for line in ax.get_lines() for y in line.get_ydata()}
    marked = labels(fig)
    assert any("paper" in lab for lab in marked) and any("goal" in lab for lab in marked)
    assert {PAPER["success"], CPU_GOAL["success"]} <= ys


def test_curriculum_widens_from_the_easy_ranges(tmp_path: Path) -> None:
    from np_throw.curriculum import Curriculum
    from np_throw.envs import ThrowEnv
    from np_throw.envs.config import load_env_config

    full = load_env_config(None)
    cur = Curriculum(full, str(ROOT / "configs" / "easy.yaml"), threshold=0.5, step=0.25)
    env = ThrowEnv(num_envs=2)
    env.set_ranges(cur.ranges())
    assert env.cfg.target.r == [1.6, 2.0] and env.cfg.object.mass == [0.5, 0.5]  # level 0: the easy ranges
    assert not cur.update(0.4) and cur.level == 0.0
    assert cur.update(0.6) and cur.level == 0.25
    env.set_ranges(cur.ranges())
    assert env.cfg.target.r == pytest.approx([1.6 - 0.25 * 0.1, 2.0 + 0.25 * 1.5])
    for _ in range(5):
        cur.update(0.9)
    env.set_ranges(cur.ranges())
    assert cur.level == 1.0 and env.cfg.target.r == pytest.approx([1.5, 3.5]) and env.cfg.object.mass == [0.1, 1.0]
    assert full.target.r == [1.5, 3.5]  # the run's own config is left as it was
    assert float(env.reset()["policy", "target"][:, 0].max()) <= 3.5

    run_dir = tmp_path / "cur"
    res = run("np_throw.train", "--config", "configs/tiny.yaml", "--run-dir", str(run_dir),
              "train.curriculum=configs/easy.yaml", "train.curriculum_threshold=0.0", "train.curriculum_step=0.5",
              "train.total_frames=384")
    assert res.returncode == 0, res.stderr
    levels = pd.read_csv(run_dir / "progress.csv")["curriculum_level"].tolist()
    assert levels == [0.0, 0.5, 1.0]
    ck = torch.load(run_dir / "latest.pt", weights_only=False)
    assert ck["curriculum_level"] == 1.0 and ck["config"]["env"]["target"]["r"] == [1.5, 3.5]


def test_reward_scale_scales_what_ppo_sees_not_the_logged_return(tmp_path: Path) -> None:
    from np_throw.train import Trainer
    from np_throw.train_config import load_config

    scale = 0.01
    trainer = Trainer(load_config(ROOT / "configs" / "tiny.yaml", [f"train.reward_scale={scale}"]), tmp_path)
    td = trainer.env.rollout(4, trainer.actor, break_when_any_done=False)
    reward = td["next", "reward"].squeeze(-1)
    ret = td["next", "episode_reward"].squeeze(-1)
    step_return = torch.diff(ret, dim=-1, prepend=torch.zeros_like(ret[..., :1]))
    assert reward.abs().max() > 0
    assert torch.allclose(reward, scale * step_return, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("matmul_dtype", ["float32", "bfloat16"])
def test_rescored_actions_give_a_zero_kl_before_the_update(tmp_path: Path, matmul_dtype: str) -> None:
    # an actor whose mean sits deep in the tanh's saturation: the collector scores the exact
    # pre-tanh samples, the loss the ones rebuilt from the rounded actions; rescoring makes the
    # two agree, so that the adaptive lr sees only the update's own KL
    from np_throw.train import Trainer
    from np_throw.train_config import load_config

    trainer = Trainer(load_config(ROOT / "configs" / "tiny.yaml", [f"train.matmul_dtype={matmul_dtype}",
                                                                  "train.action_dist=tanh_normal"]), tmp_path)
    with torch.no_grad():
        trainer.actor.module[0].module.body.mlp[-1].bias.fill_(9.0)
        t = trainer.cfg.train
        collector = trainer.collector(t.num_envs * t.horizon)
        td = next(iter(collector)).reshape(t.num_envs, -1)
        collector.shutdown()
        assert (td["action"].abs() > 0.9999).float().mean() > 0.5
        trainer.gae(td)
        before = float(trainer.loss(td.reshape(-1))["kl_approx"])
        trainer.rescore(td)
        after = float(trainer.loss(td.reshape(-1))["kl_approx"])
    assert before > 0.1
    assert after == pytest.approx(0.0, abs=1e-6)


def test_kl_sources_reports_a_zero_kl_for_rescored_actions(tiny_run: Path) -> None:
    # np_throw.tools.kl_sources: the rescored KL before any update is 0, and every sample of the
    # batch is counted as saturated or not
    res = run("np_throw.tools.kl_sources", str(tiny_run), str(tiny_run / "latest.pt"), "--saturated", "0.5")
    assert res.returncode == 0, res.stderr[-3000:]
    before = re.search(r"before any update: KL (\S+) \(collector's log-probs\), (\S+) \(rescored\)", res.stdout)
    assert before is not None, res.stdout
    assert float(before.group(2)) == pytest.approx(0.0, abs=1e-4)
    counts = [int(n) for n in re.findall(r"\| > 1 for \d+ of (\d+)", res.stdout)]
    t = yaml.safe_load((tiny_run / "config.yaml").read_text())["train"]
    assert len(counts) == 2 and sum(counts) == t["num_envs"] * t["horizon"]


def test_reward_schedule_changes_the_weights_at_the_stated_frames(tmp_path: Path) -> None:
    from np_throw.train import Trainer
    from np_throw.train_config import load_config

    schedule = ("train.reward_schedule=[{frames: 128, set: {live_thrown: 0.0}},"
                " {frames: 256, set: {after_release_only: [velocity_to_target]}}]")
    run_dir = tmp_path / "staged"
    res = run("np_throw.train", "--config", "configs/tiny.yaml", "--run-dir", str(run_dir),
              "train.total_frames=384", schedule)
    assert res.returncode == 0, res.stderr[-3000:]
    df = pd.read_csv(run_dir / "progress.csv")
    assert df["frames"].tolist() == [128, 256, 384]
    assert df["reward_stage"].tolist() == [0, 1, 2]  # the stage each batch was collected under
    assert "reward stage 2 from 256 frames" in res.stdout

    cfg = load_config(run_dir / "config.yaml")
    trainer = Trainer(cfg, run_dir)
    assert trainer.env.base_env.cfg.reward.live_thrown == 10.0  # frame 0: the run's env.reward
    trainer.load(run_dir / "latest.pt")
    live = trainer.env.base_env.cfg.reward
    assert live.live_thrown == 0.0 and live.after_release_only == ["velocity_to_target"]
    assert cfg.env.reward.live_thrown == 10.0 and cfg.env.reward.after_release_only == []  # base kept


@pytest.mark.parametrize("schedule, message", [
    ("[{frames: 10, set: {live: 0.0}}]", "unknown keys ['live']"),
    ("[{frames: 20, set: {live_thrown: 0.0}}, {frames: 10, set: {jerk: 0.0}}]", "frame order"),
    ("[{frames: 10, set: {after_release_only: [nothing]}}]", "unknown reward terms"),
    ("[{frames: 10, set: {}}]", "non-empty mapping"),
])
def test_bad_reward_schedule_is_a_clear_error(schedule: str, message: str) -> None:
    from np_throw.config import ConfigError
    from np_throw.train_config import load_config

    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_config(ROOT / "configs" / "tiny.yaml", [f"train.reward_schedule={schedule}"])


def test_max_wall_time_stops_after_the_iteration_that_reaches_it(tmp_path: Path) -> None:
    from np_throw.train import Trainer
    from np_throw.train_config import load_config

    cfg = load_config(ROOT / "configs" / "tiny.yaml", ["train.total_frames=512", "train.max_wall_time_s=1e-6"])
    trainer = Trainer(cfg, tmp_path)
    trainer.run()
    assert trainer.iteration == 1 and trainer.frames == 128  # not the 4 iterations of total_frames
    assert pd.read_csv(tmp_path / "progress.csv")["iteration"].tolist() == [1]
    again = Trainer(cfg, tmp_path)
    again.load(tmp_path / "latest.pt")
    again.run()  # the saved wall time already exceeds the limit: nothing more
    assert again.iteration == 1


def test_resume_continues_the_random_streams(tmp_path: Path) -> None:
    from np_throw.train import Trainer
    from np_throw.train_config import load_config

    cfg = load_config(ROOT / "configs" / "tiny.yaml")
    trainer = Trainer(cfg, tmp_path)
    trainer.run()
    gen = trainer.env.base_env.generator
    following = (torch.rand(4), torch.rand(4, generator=gen))  # what an uninterrupted run draws next
    again = Trainer(cfg, tmp_path)  # seeds both streams from train.seed, as at the start
    restarted = (torch.rand(4), torch.rand(4, generator=again.env.base_env.generator))
    again = Trainer(cfg, tmp_path)
    again.load(tmp_path / "latest.pt")
    resumed = (torch.rand(4), torch.rand(4, generator=again.env.base_env.generator))
    for a, b, c in zip(following, resumed, restarted, strict=True):
        assert torch.equal(a, b) and not torch.equal(a, c)


def test_resume_from_a_checkpoint_without_optimizer_state(tiny_run: Path, tmp_path: Path) -> None:
    """A shipped checkpoint (checkpoints/, optimizer stripped) continues training: the networks
    and counters come back, Adam starts afresh."""
    from np_throw.train import Trainer
    from np_throw.train_config import load_config

    ck = torch.load(tiny_run / "latest.pt", weights_only=False)
    del ck["optim"]
    torch.save(ck, tmp_path / "stripped.pt")
    again = Trainer(load_config(ROOT / "configs" / "tiny.yaml"), tmp_path)
    again.load(tmp_path / "stripped.pt")
    assert again.iteration == ck["iteration"] and again.frames == ck["frames"]
    for name, value in again.actor.state_dict().items():
        assert torch.equal(value, ck["actor"][name])
    assert not again.optim.state  # no moments yet


def test_init_from_starts_a_new_run_from_another_runs_networks(tiny_run: Path, tmp_path: Path) -> None:
    """train.init_from (fine-tuning): the networks, observation statistics and learning rate
    come from the checkpoint, the counters and Adam start afresh; the run trains from there."""
    from np_throw.train import Trainer
    from np_throw.train_config import load_config

    ck = torch.load(tiny_run / "latest.pt", weights_only=False)
    cfg = load_config(ROOT / "configs" / "tiny.yaml", [f"train.init_from={tiny_run / 'latest.pt'}"])
    fresh = Trainer(load_config(ROOT / "configs" / "tiny.yaml"), tmp_path / "fresh")
    tuned = Trainer(cfg, tmp_path / "tuned")
    tuned.start_from(Path(cfg.train.init_from))
    assert tuned.iteration == 0 and tuned.frames == 0 and not tuned.optim.state
    assert tuned.lr == ck["lr"] and tuned.optim.param_groups[0]["lr"] == ck["lr"]
    for name, value in tuned.actor.state_dict().items():
        assert torch.equal(value, ck["actor"][name])
    assert any(not torch.equal(v, ck["actor"][k]) for k, v in fresh.actor.state_dict().items())
    # from the command line, into a run that then trains its own iterations
    res = run("np_throw.train", "--config", "configs/tiny.yaml", "--run-dir", str(tmp_path / "cli"),
              f"train.init_from={tiny_run / 'latest.pt'}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "started from" in res.stdout
    assert pd.read_csv(tmp_path / "cli" / "progress.csv")["iteration"].tolist() == [1, 2]
    bad = run("np_throw.train", "--config", "configs/tiny.yaml", "--run-dir", str(tmp_path / "bad"),
              f"train.init_from={tmp_path / 'missing.pt'}")
    assert bad.returncode != 0 and "missing.pt" in bad.stderr


def test_periodic_eval_keeps_the_best_evaluated_policy_and_evaluate_repeats_it(tmp_path: Path) -> None:
    from np_throw.train import Trainer
    from np_throw.train_config import load_config

    overrides = ["train.total_frames=384", "train.eval_every=2", "train.eval_timestep=0.001"]
    cfg = load_config(ROOT / "configs" / "tiny.yaml", [*overrides, "train.eval_configs=6", "train.snapshot_every=2"])
    Trainer(cfg, tmp_path).run()
    df = pd.read_csv(tmp_path / "progress.csv")
    snapshot = torch.load(tmp_path / "snapshots" / "iter_0002.pt", weights_only=False)
    assert sorted(p.name for p in (tmp_path / "snapshots").iterdir()) == ["iter_0002.pt"]
    assert snapshot["iteration"] == 2 and snapshot["frames"] == 256
    # np_throw.tools.snapshot_study judges the snapshot on the run's evaluation set: its bands add up
    # to the periodic evaluation of the same iteration
    res = run("np_throw.tools.snapshot_study", str(tmp_path), "env.sim.timestep=0.001")
    assert res.returncode == 0, res.stderr[-3000:]
    study = pd.read_csv(tmp_path / "snapshot_study.csv")
    assert study["iteration"].unique().tolist() == [2] and len(study) == 4
    r_t = pd.read_csv(tmp_path / "eval_configs.csv")["r_t"]
    counts = pd.cut(r_t, [1.5, 2.0, 2.5, 3.0, 3.5], include_lowest=True).value_counts(sort=False).to_numpy()
    total = (study["success"].fillna(0.0).to_numpy() * counts).sum() / counts.sum()
    assert total == pytest.approx(df.loc[df["iteration"] == 2, "eval_success"].item())
    assert (tmp_path / "snapshot_study.png").is_file()
    assert df["eval_success"].notna().tolist() == [False, True, True]  # every 2nd iteration and the last
    assert (df["eval_s"].dropna() > 0).all()
    assert len(pd.read_csv(tmp_path / "eval_configs.csv")) == 6
    from np_throw.plot import plot_runs

    assert plot_runs([tmp_path], tmp_path / "fig").is_file()  # with the evaluation markers
    best = df.loc[df["eval_success"].idxmax()]  # first of equals, as best.pt keeps the first
    assert torch.load(tmp_path / "best.pt", weights_only=False)["iteration"] == best["iteration"]
    summary = evaluate(tmp_path / "best.pt", configs=tmp_path / "eval_configs.csv",
                       overrides=["env.sim.timestep=0.001"], progress=False)
    assert summary["success_rate"] == pytest.approx(best["eval_success"])
    # rel 2e-3: a network rebuilt in another allocation can differ from the first in the last bit of
    # a matrix product, and contacts grow that to ~3e-4 m of one episode's error (measured)
    assert summary["mean_error_m"] == pytest.approx(best["eval_error_m"], rel=REPEAT_REL)
    # a resumed run evaluates on the same configurations: the last policy evaluates the same again
    again = Trainer(load_config(ROOT / "configs" / "tiny.yaml", [*overrides, "train.eval_configs=99"]), tmp_path)
    again.load(tmp_path / "latest.pt")
    assert len(again.evaluator.table) == 6
    assert again.periodic_eval(last=True)["eval_error_m"] == pytest.approx(df["eval_error_m"].iloc[-1], rel=REPEAT_REL)


def test_bad_eval_and_snapshot_settings_are_a_clear_error() -> None:
    from np_throw.config import ConfigError
    from np_throw.train_config import load_config

    with pytest.raises(ConfigError, match="train.eval_every"):
        load_config(ROOT / "configs" / "tiny.yaml", ["train.eval_every=-1"])
    with pytest.raises(ConfigError, match="train.snapshot_every"):
        load_config(ROOT / "configs" / "tiny.yaml", ["train.snapshot_every=-2"])
