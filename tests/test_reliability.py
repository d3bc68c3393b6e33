"""Bad input and failures, case by case: nothing unsafe reaches the robot, no bad input becomes a
traceback or a silent wrong result, and a killed training run resumes with nothing lost
(docs/reliability.md lists what is checked where)."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from np_throw.checkpoint import SHIPPED_POLICY, CheckpointError
from np_throw.config import ConfigError
from np_throw.deploy.__main__ import kinematic_gate, planned_wrist
from np_throw.deploy.__main__ import main as deploy
from np_throw.envs import make_env
from np_throw.envs.config import load_env_config
from np_throw.envs.transforms import RAW_ACTION_KEY
from np_throw.evaluate import evaluate
from np_throw.planning.config import PlanConfig
from np_throw.planning.plan import main as plan
from np_throw.rollout import CONFIG_COLUMNS, read_configs
from np_throw.sysid.logs import LogError, read_log
from np_throw.train import trim_progress
from np_throw.train_config import load_config
from np_throw.ur5e import Trajectory, read_trajectory, write_trajectory

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / SHIPPED_POLICY
TINY = str(ROOT / "configs" / "tiny.yaml")


def run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def one_error_line(res: subprocess.CompletedProcess) -> str:
    """The command failed as bad input: exit 2, one ``error:`` line and no traceback."""
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    assert "Traceback" not in res.stderr, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, res.stderr
    return lines[0]


# ------------------------------------------------------------------ the robot path


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("plan") / "throw"
    code = plan(["--checkpoint", str(CHECKPOINT), "--target", "2.0", "0.15", "--object", "wood_block",
                 "--candidates", "6", "--out", str(out)])
    assert code == 0
    return out


def test_an_export_is_sealed_and_streams(exported: Path, tmp_path: Path) -> None:
    summary = json.loads((exported / "summary.json").read_text())
    assert summary["exported"] and set(summary["trajectory"]["sha256"]) == {"trajectory.csv", "trajectory.npz"}
    copy = tmp_path / "throw"
    shutil.copytree(exported, copy)
    assert deploy(["--trajectory", str(copy / "trajectory.csv"), "--dry-run"]) == 0
    assert deploy(["--trajectory", str(copy / "trajectory.npz"), "--dry-run"]) == 0


def test_a_refused_plan_leaves_nothing_deployable(exported: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "throw"
    shutil.copytree(exported, out)
    code = plan(["--checkpoint", str(CHECKPOINT), "--target", "6.0", "0.5", "--object", "wood_block",
                 "--candidates", "2", "--out", str(out)])
    assert code == 1
    assert not (out / "trajectory.csv").exists() and not (out / "trajectory.npz").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exported"] is False and summary["target"]["r_m"] == 6.0
    shutil.copy(exported / "trajectory.csv", out / "trajectory.csv")  # the old stream put back by hand
    capsys.readouterr()
    assert deploy(["--trajectory", str(out / "trajectory.csv"), "--dry-run"]) == 1
    assert "refused by the safety gate" in capsys.readouterr().err
    assert not (out / "robot_log_dry_run.csv").exists()


def test_deploy_refuses_an_edited_or_unsealed_stream(exported: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "throw"
    shutil.copytree(exported, out)
    csv = out / "trajectory.csv"
    df = pd.read_csv(csv)
    df.loc[len(df) // 2, "qd_2"] += 1e-3  # a hand edit the joint checks alone would let through
    df.to_csv(csv, index=False, float_format="%.10g")
    assert deploy(["--trajectory", str(csv), "--dry-run"]) == 1
    assert "not the file the safety gate passed" in capsys.readouterr().err
    (out / "summary.json").unlink()
    assert deploy(["--trajectory", str(csv), "--dry-run"]) == 1
    assert "--unplanned" in capsys.readouterr().err


def shifted(traj, row: int, joint: int, dq: float, spike: bool = False):
    """``traj`` with q of ``joint`` moved by ``dq`` from ``row`` on (or at that row only)."""
    q = traj.q.copy()
    q[row:row + 1 if spike else None, joint] += dq
    return type(traj)(time=traj.time, q=q, qd=traj.qd, qdd=traj.qdd, jerk=traj.jerk, derived=traj.derived)


def model_of(exported: Path) -> tuple[PlanConfig, object]:
    """The joint map and the env model the export was planned on (its summary's wrist)."""
    wrist = planned_wrist(exported / "trajectory.csv")
    return PlanConfig().for_wrist(wrist), load_env_config(None, [f"env.robot.wrist={wrist}"])


@pytest.mark.parametrize("dq,spike", [(0.5, False), (1.0, True), (0.15, False)])
def test_deploy_gate_refuses_position_jumps(exported: Path, dq: float, spike: bool) -> None:
    traj = read_trajectory(exported / "trajectory.csv")
    plan_cfg, env = model_of(exported)
    assert kinematic_gate(traj, plan_cfg, env, 0.01) == []
    bad = kinematic_gate(shifted(traj, len(traj) // 3, 2, dq, spike), plan_cfg, env, 0.01)
    assert any(v.limit == "continuity" and "drift" not in v.where for v in bad), [str(v) for v in bad]


def test_deploy_gate_refuses_small_steps_that_add_up(exported: Path) -> None:
    traj = read_trajectory(exported / "trajectory.csv")
    q = traj.q.copy()
    q[:, 2] += 5e-5 * np.arange(len(q))  # each row within the step tolerance, 0.1 rad in all
    crept = type(traj)(time=traj.time, q=q, qd=traj.qd, qdd=traj.qdd, jerk=traj.jerk, derived=True)
    bad = kinematic_gate(crept, *model_of(exported), 0.01)
    assert [v.where for v in bad if v.limit == "continuity"] == ["elbow (drift over the stream)"]


def test_deploy_gate_checks_held_joints_and_the_accelerations_of_the_velocities(exported: Path) -> None:
    traj = read_trajectory(exported / "trajectory.npz")
    assert not traj.derived
    plan_cfg, env = model_of(exported)
    assert kinematic_gate(traj, plan_cfg, env, None) == []
    zero_qdd = type(traj)(time=traj.time, q=traj.q, qd=traj.qd, qdd=np.zeros_like(traj.qdd), jerk=traj.jerk)
    fast = type(traj)(time=traj.time, q=traj.q, qd=traj.qd * 1.0, qdd=zero_qdd.qdd, jerk=traj.jerk)
    fast.qd[100:101, 2] += 0.2  # a jolt the file's own (zero) accelerations do not show
    assert "joint_acceleration" in {v.limit for v in kinematic_gate(fast, plan_cfg, env, None)}
    wrist = type(traj)(time=traj.time, q=traj.q, qd=traj.qd.copy(), qdd=traj.qdd, jerk=traj.jerk)
    wrist.qd[50:60, 5] = 1e-3  # wrist_3 is held: it must not be commanded to move
    assert any("held joints" in v.where for v in kinematic_gate(wrist, plan_cfg, env, None))


def test_unplanned_does_not_override_a_refusal(exported: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "throw"
    shutil.copytree(exported, out)
    summary = json.loads((out / "summary.json").read_text())
    summary["exported"] = False
    (out / "summary.json").write_text(json.dumps(summary))
    assert deploy(["--trajectory", str(out / "trajectory.csv"), "--dry-run", "--unplanned"]) == 1
    assert "refused by the safety gate" in capsys.readouterr().err


def test_deploy_gate_limits_are_exact_and_the_slack_is_only_on_derived_accelerations(exported: Path) -> None:
    traj = read_trajectory(exported / "trajectory.csv")
    assert traj.derived
    plan_cfg, env = model_of(exported)
    fast = type(traj)(time=traj.time, q=traj.q, qd=traj.qd * (3.025 / np.abs(traj.qd).max()), qdd=traj.qdd,
                      jerk=traj.jerk, derived=True)
    limits = {v.limit for v in kinematic_gate(fast, plan_cfg, env, 0.01)}
    assert "joint_velocity" in limits  # 3.025 > 3.0 rad/s although the acceleration slack is 1 %


def test_deploy_says_the_robot_did_not_move_for_a_wrong_rate(tmp_path: Path, capsys) -> None:
    t = np.arange(250) / 250
    q = np.tile([0.0, -0.8, 1.6, 2.3 - np.pi, np.pi / 2, 0.0], (len(t), 1))
    z = np.zeros_like(q)
    csv, _ = write_trajectory(Trajectory(time=t, q=q, qd=z, qdd=z, jerk=z), tmp_path)
    assert deploy(["--trajectory", str(csv), "--dry-run", "--unplanned"]) == 1
    err = capsys.readouterr().err
    assert "250 Hz" in err and "did not move" in err and "log in" not in err


@pytest.mark.parametrize("content", [b"", b"not,a,trajectory\n1,2,3\n", b"PK\x03\x04garbage"])
def test_deploy_bad_files_are_bad_input(tmp_path: Path, content: bytes, capsys) -> None:
    for name in ("trajectory.csv", "trajectory.npz"):
        path = tmp_path / name
        path.write_bytes(content)
        assert deploy(["--trajectory", str(path), "--dry-run"]) == 2
        assert str(path) in capsys.readouterr().err


def test_plan_with_a_text_file_as_checkpoint_is_bad_input(tmp_path: Path, capsys) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    assert plan(["--checkpoint", str(notes), "--target", "2.0", "0.15", "--object", "wood_block"]) == 2
    assert "notes.txt: not a readable checkpoint" in capsys.readouterr().err


# ------------------------------------------------------------------ configs


@pytest.mark.parametrize("override,field", [
    ("env.task.success_radius=.inf", "env.task.success_radius"),
    ("env.robot.qd_limit=.inf", "env.robot.qd_limit"),
    ("train.clip=.inf", "train.clip"),
    ("train.max_grad_norm=-1", "train.max_grad_norm"),
    ("env.sim.impratio=-1", "env.sim.impratio"),
    ("env.sim.contact_gap=-1", "env.sim.contact_gap"),
    ("env.tray.friction=-1", "env.tray.friction"),
    ("env.init.center=[50,50]", "env.init.center"),
    ("env.robot.link_masses=[0,0,0,0,0,0]", "env.robot.link_masses"),
    ("train.device=5", "train.device"),
    ("env.object.estimate_noise={mass: abc}", "env.object.estimate_noise.mass"),
    ("env.sim=[]", "env.sim"),
    ("env=[]", "section.key=value"),
    ("trian.lr=1", "trian.lr"),
])
def test_bad_config_values_are_refused_by_name(override: str, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.").replace("[", r"\[")):
        load_config(None, [override])


@pytest.mark.parametrize("text,why", [("", "empty"), ("# nothing\n", "empty"), ("env: []\n", "env"),
                                      ("env:\n", "env"), ("- 1\n", "mapping"), ("env: {sim: {timestep: [}\n", "YAML")])
def test_bad_config_files_are_refused(tmp_path: Path, text: str, why: str) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=why):
        load_config(path)


def test_train_bad_config_is_one_line_and_exit_2(tmp_path: Path) -> None:
    line = one_error_line(run("np_throw.train", "--config", TINY, "--run-dir", str(tmp_path / "r"), "train.device=5"))
    assert "train.device" in line and not (tmp_path / "r" / "config.yaml").exists()
    line = one_error_line(run("np_throw.train", "--config", TINY, "--run-dir", str(ROOT / "README.md" / "r")))
    assert "README.md" in line  # a run dir that cannot be created


# ------------------------------------------------------------------ resume


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("runs") / "tiny"
    res = run("np_throw.train", "--config", TINY, "--run-dir", str(run_dir))
    assert res.returncode == 0, res.stderr[-3000:]
    return run_dir


@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage"])
def test_resume_from_a_damaged_checkpoint_names_it_and_offers_best(tiny_run: Path, tmp_path: Path,
                                                                   damage: str) -> None:
    copy = tmp_path / "tiny"
    shutil.copytree(tiny_run, copy)
    latest = copy / "latest.pt"
    data = latest.read_bytes()
    latest.write_bytes({"truncated": data[:len(data) // 2], "empty": b"", "garbage": b"hello"}[damage])
    before = (copy / "config.yaml").read_bytes()
    line = one_error_line(run("np_throw.train", "--run-dir", str(copy), "--resume"))
    assert str(latest) in line and "best.pt" in line
    assert (copy / "config.yaml").read_bytes() == before


def test_resume_with_a_misfitting_override_changes_nothing(tiny_run: Path, tmp_path: Path) -> None:
    copy = tmp_path / "tiny"
    shutil.copytree(tiny_run, copy)
    before = {p.name: p.read_bytes() for p in copy.iterdir() if p.is_file()}
    line = one_error_line(run("np_throw.train", "--run-dir", str(copy), "--resume", "train.actor_hidden=[64,64]"))
    assert "does not fit" in line
    assert {p.name: p.read_bytes() for p in copy.iterdir() if p.is_file()} == before
    line = one_error_line(run("np_throw.train", "--config", TINY, "--run-dir", str(copy), "--resume"))
    assert "--resume" in line and "--config" in line


def test_a_torn_last_progress_line_is_dropped(tmp_path: Path) -> None:
    path = tmp_path / "progress.csv"
    path.write_text("iteration,frames\n1,128\n2,256\n3,38")
    trim_progress(tmp_path, 2)
    assert pd.read_csv(path)["iteration"].tolist() == [1, 2]
    path.write_text("iteration,frames\n1,128\n2,256\n3,384\n")
    trim_progress(tmp_path, 2)
    assert pd.read_csv(path)["iteration"].tolist() == [1, 2]


def test_a_failed_checkpoint_write_keeps_the_last_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from np_throw.train import Trainer

    trainer = Trainer(load_config(TINY), tmp_path)
    good = trainer.save("latest.pt").read_bytes()

    def full_disk(obj, f, *args, **kwargs):
        Path(f).write_bytes(b"half a checkpoint")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", full_disk)
    with pytest.raises(OSError, match="latest.pt"):
        trainer.save("latest.pt")
    assert (tmp_path / "latest.pt").read_bytes() == good
    assert not list(tmp_path.glob("*.tmp"))


KILL_IN_SAVE = """
import os, signal, sys, torch
real, calls = torch.save, [0]
def save(obj, f, *a, **k):
    calls[0] += 1
    if calls[0] == int(os.environ["KILL_AT_SAVE"]):
        real(obj, f, *a, **k)
        with open(f, "r+b") as fh:
            fh.truncate(os.path.getsize(f) // 2)
        os.kill(os.getpid(), signal.SIGKILL)
    return real(obj, f, *a, **k)
torch.save = save
from np_throw.train import main
main(sys.argv[1:])
"""


def progress_lines(run_dir: Path) -> int:
    """Lines of a run's progress.csv as they are on disk (a torn last line counts)."""
    with (run_dir / "progress.csv").open("rb") as fh:
        return sum(1 for _ in fh)


def test_training_killed_at_random_moments_resumes_to_the_same_end(tmp_path: Path) -> None:
    """SIGKILL at random moments and once in the middle of a checkpoint write; each restart
    resumes; the run ends with every iteration once and the frames of an uninterrupted run."""
    frames = 2048  # 16 iterations of tiny.yaml's 128 frames
    args = ["--config", TINY, "train.total_frames=" + str(frames)]
    ref = tmp_path / "uninterrupted"
    assert run("np_throw.train", *args, "--run-dir", str(ref)).returncode == 0
    run_dir = tmp_path / "killed"
    env = {**os.environ, "KILL_AT_SAVE": "5", "MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": "68719476736",
           "MALLOC_TOP_PAD_": "1073741824"}
    first = subprocess.run([sys.executable, "-c", KILL_IN_SAVE, *args, "--run-dir", str(run_dir)], cwd=ROOT,
                           env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == -signal.SIGKILL  # died inside its 5th checkpoint write
    rng = random.Random(0)
    rows = [progress_lines(run_dir)]
    kills = 0
    for _ in range(4):  # killed at random moments of training (start-up time varies with the machine)
        proc = subprocess.Popen([sys.executable, "-m", "np_throw.train", "--run-dir", str(run_dir), "--resume"],
                                cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 300
        while proc.poll() is None and progress_lines(run_dir) <= rows[-1] and time.monotonic() < deadline:
            time.sleep(0.05)  # until this run has logged an iteration of its own
        time.sleep(rng.uniform(0.0, 0.6))  # then somewhere in a later iteration or checkpoint write
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait()
        rows.append(progress_lines(run_dir))
    assert kills >= 1 and any(b > a for a, b in zip(rows[:-1], rows[1:], strict=True)), \
        f"no kill landed mid-training: {kills} kills, progress lines {rows}"
    last = subprocess.run([sys.executable, "-m", "np_throw.train", "--run-dir", str(run_dir), "--resume"], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=600)
    assert last.returncode == 0, last.stderr[-2000:]
    progress = pd.read_csv(run_dir / "progress.csv")
    assert progress["iteration"].tolist() == list(range(1, frames // 128 + 1))
    assert progress["frames"].tolist() == pd.read_csv(ref / "progress.csv")["frames"].tolist()
    end = torch.load(run_dir / "latest.pt", weights_only=False)
    assert end["frames"] == torch.load(ref / "latest.pt", weights_only=False)["frames"] == frames
    assert not list(run_dir.glob("*.tmp"))


# ------------------------------------------------------------------ evaluate


def test_evaluate_refuses_bad_checkpoints(tiny_run: Path, tmp_path: Path) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text("hello")
    with pytest.raises(CheckpointError, match="notes.txt"):
        evaluate(notes, num_configs=2, progress=False)
    ck = torch.load(tiny_run / "latest.pt", weights_only=False)
    ck["config"]["env"]["task"]["obs_history"] = 3
    other = tmp_path / "other.pt"
    torch.save(ck, other)
    with pytest.raises(CheckpointError, match="does not fit"):
        evaluate(other, num_configs=2, progress=False)
    res = run("np_throw.evaluate", "--checkpoint", str(tiny_run / "latest.pt"), "--batch", "0")
    assert res.returncode == 2 and "Traceback" not in res.stderr  # argparse's own error, before any work
    assert "error: argument --batch: expected an integer in [1," in res.stderr


def configs_csv(tmp_path: Path, **change: object) -> Path:
    row = {"q1": -0.7854, "q2": 1.5708, "q3": -0.7854, "r_t": 2.0, "z_t": 0.5, "mass": 0.5, "width": 0.1,
           "height": 0.1, "mu_s": 0.6, "mu_k": 0.5}
    df = pd.DataFrame([row, {**row, **change}])[CONFIG_COLUMNS]
    path = tmp_path / "configs.csv"
    df.to_csv(path, index=False)
    return path


@pytest.mark.parametrize("change,match", [({"r_t": 100.0}, "r_t"), ({"z_t": -5.0}, "z_t"), ({"q1": 50.0}, "q1"),
                                          ({"mass": 1e6}, "mass"), ({"mu_s": "high"}, "mu_s")])
def test_configs_rows_are_checked_with_their_line(tmp_path: Path, change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=rf"configs.csv:3: {match}"):
        read_configs(configs_csv(tmp_path, **change), load_env_config(None))


@pytest.mark.parametrize("text", ["", ",".join(CONFIG_COLUMNS) + "\n"])
def test_empty_configs_files_are_named(tmp_path: Path, text: str) -> None:
    path = tmp_path / "empty.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match="empty.csv"):
        read_configs(path)


# ------------------------------------------------------------------ the env


@pytest.mark.parametrize("dtype", [torch.float64, torch.int64])
def test_env_casts_actions_before_stepping(dtype: torch.dtype) -> None:
    env = make_env(num_envs=2, normalize=False)
    td = env.reset()
    td["action"] = torch.ones(2, 3, dtype=dtype)
    out = env.step(td)
    assert out["next", "policy", "last_action"].dtype == torch.float32


def test_env_refuses_a_bad_action_before_anything_steps() -> None:
    env = make_env(num_envs=2, normalize=False)
    td = env.reset()
    q = env.base_env.sim.arm_q.copy()
    td["action"] = torch.ones(2, 3, dtype=torch.bool)
    with pytest.raises(ValueError, match="action"):
        env.step(td)
    np.testing.assert_array_equal(env.base_env.sim.arm_q, q)
    assert int(env.base_env._steps.sum()) == 0


def test_the_policy_observes_the_clamped_action() -> None:
    env = make_env(num_envs=2, normalize=False)
    td = env.reset()
    td["action"] = torch.tensor([[1e6, -1e6, 0.5]] * 2)
    out = env.step(td)["next"]
    assert out["policy", "last_action"].tolist() == [[1.0, -1.0, 0.5]] * 2
    assert out[RAW_ACTION_KEY].abs().max() <= 1.0


# ------------------------------------------------------------------ sysid inputs


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("syn")
    res = run("np_throw.sysid", "excite", "--out", str(out), "--simulate", "--quiet",
              "sysid.excite.num_trajectories=3", "env.sim.timestep=0.002")
    assert res.returncode == 0, res.stderr
    return out / "logs"


def test_sysid_refuses_a_log_given_twice(logs: Path, tmp_path: Path) -> None:
    first = sorted(logs.glob("*.csv"))[0]
    line = one_error_line(run("np_throw.sysid", "diagnose", "--measured", str(logs), str(first), "--out",
                              str(tmp_path / "d"), "--quiet"))
    assert "given twice" in line and first.name in line


def test_sysid_refuses_an_implausible_value_with_its_line(logs: Path, tmp_path: Path) -> None:
    src = sorted(logs.glob("*.csv"))[0]
    lines = src.read_text().splitlines()
    cells = lines[5].split(",")
    cells[2] = "1e300"
    lines[5] = ",".join(cells)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"bad.csv:6: .* beyond a UR joint's range"):
        read_log(bad)


def test_sysid_says_which_inputs_it_skipped(logs: Path, tmp_path: Path) -> None:
    empty = tmp_path / "nothing_here"
    empty.mkdir()
    res = run("np_throw.sysid", "fit", "--measured", str(empty), str(logs), "--out", str(tmp_path / "f"),
              "--quiet", "sysid.gain_samples=4", "sysid.max_iter=1", "env.sim.timestep=0.002")
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"skipped {empty}: no CSV files" in res.stderr
