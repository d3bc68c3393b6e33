"""Planning: the safety gate (one test per refusal), the export, the joint map, the CLI, pictures."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.envs.config import load_env_config
from np_throw.planning.config import PlanConfig, SafetyConfig
from np_throw.planning.geometry import ThrowGeometry
from np_throw.planning.objects import PRESETS, parse_object
from np_throw.planning.plan import assess, export, main, parse_q0, plan_throw
from np_throw.planning.safety import SafetyError, check_clearance, check_ee_speed, check_joints, check_success, gate
from np_throw.ur5e import TRAJECTORY_COLUMNS, Trajectory, planar_to_ur, read_trajectory, ur_to_planar

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / SHIPPED_POLICY
PLAN = PlanConfig()
HOME = np.array([-math.pi / 4, math.pi / 2, -math.pi / 4])


def still(n: int = 501, rate: float = 500.0) -> Trajectory:
    """The arm at rest at home (UR order)."""
    t = np.arange(n) / rate
    q = np.repeat(planar_to_ur(HOME, PLAN)[None], n, 0)
    z = np.zeros_like(q)
    return Trajectory(time=t, q=q, qd=z.copy(), qdd=z.copy(), jerk=z.copy())


# ------------------------------------------------------------------ the gate on synthetic arrays

# the synthetic arrays below change q, qd or qdd alone, which breaks continuity too (q no longer the
# integral of qd); these tests are about the other limits (continuity: tests/test_reliability.py)
LOOSE = SafetyConfig(continuity_tolerance=10.0, drift_tolerance=10.0)


@pytest.mark.parametrize("field,limit,column,joint", [
    ("q", "joint_position", 3, "wrist_1"),
    ("qd", "joint_velocity", 2, "elbow"),
    ("qdd", "joint_acceleration", 1, "shoulder"),
])
def test_gate_refuses_each_joint_limit_naming_joint_and_time(field, limit, column, joint):
    s = LOOSE
    traj = still()
    bound = {"q": s.q_limit[column], "qd": s.qd_limit, "qdd": s.qdd_limit}[field]
    getattr(traj, field)[200:210, column] = -1.1 * bound  # from t = 0.4 s
    (v,) = check_joints(traj, s)
    assert (v.limit, v.where) == (limit, joint)
    assert v.time == pytest.approx(0.4) and v.value == pytest.approx(1.1 * bound) and v.bound == bound
    assert "t = 0.400 s" in str(v) and joint in str(v)
    getattr(traj, field)[200:210, column] = bound  # exactly at the limit is allowed
    assert check_joints(traj, s) == []


def test_gate_refuses_ee_speed_and_the_limit_is_configurable():
    t = np.arange(100) / 100.0
    speed = np.where(t > 0.5, 5.2, 1.0)
    (v,) = check_ee_speed(t, speed, SafetyConfig(), "commanded")
    assert v.limit == "ee_speed" and v.time == pytest.approx(0.51) and "5.200 m/s" in str(v)
    assert check_ee_speed(t, speed, SafetyConfig(ee_speed_limit=6.0), "commanded") == []


def test_clearance_arm_into_stand_tray_into_floor_object_until_release():
    geom = ThrowGeometry(load_env_config(None), PLAN.clearance_pairs)
    t = np.array([0.0, 0.1, 0.2])
    q = np.array([HOME, [math.pi / 2, 0.0, 0.0], HOME])  # the upper arm points straight down into the stand
    tr = geom.clearance(t, q)
    assert tr.distance[0] > 0.05 and tr.distance[1] < 0 and tr.pair[1] == "upper_arm_geom-stand"
    (v,) = check_clearance(tr, SafetyConfig())
    assert v.limit == "clearance" and v.time == pytest.approx(0.1) and "stand" in str(v)
    # reaching down far enough puts the tray into the floor
    low = np.array([[1.2, 0.2, 0.3]])
    assert geom.tray_position(low)[0, 2] < 0.1  # the tray site within half a tray length of the floor
    tray_only = ThrowGeometry(load_env_config(None), ["tray"])
    tr = tray_only.clearance(np.array([0.0]), low)
    assert tr.distance[0] < 0 and tr.pair[0] == "tray-floor"
    # the object under the floor counts while on the tray, not after the release
    geom.set_object(0.1, 0.1)
    obj = np.array([[2.0, -0.2, 0.0]] * 3)
    tr = geom.clearance(t, np.array([HOME] * 3), obj, object_until=0.15)
    assert tr.pair[0] == "object-floor" and tr.distance[0] < -0.1
    assert tr.distance[2] > 0.05  # released: the object is not checked
    assert check_clearance(tr, SafetyConfig(min_clearance=0.0))[0].time == pytest.approx(0.0)


def test_gate_refuses_a_miss_unless_forced():
    (v,) = check_success(False, 0.8, True, SafetyConfig())
    assert v.limit == "success" and "outside the basket" in str(v)
    assert check_success(False, 0.8, True, SafetyConfig(require_success=False)) == []
    assert check_success(True, 0.1, True, SafetyConfig()) == []


def test_gate_passes_a_safe_still_trajectory_and_lists_all_refusals():
    traj = still()
    speeds = {"commanded": (traj.time, np.zeros(len(traj)))}
    assert gate(traj, SafetyConfig(), ee_speeds=speeds, clearance=None, success=True, error=0.0, crossed=True) == []
    traj.qd[10, 1] = 9.0
    out = gate(traj, LOOSE, ee_speeds={"commanded": (traj.time, np.full(len(traj), 7.0))}, clearance=None,
               success=False, error=1.0, crossed=False)
    assert {v.limit for v in out} == {"joint_velocity", "ee_speed", "success"}
    assert "export refused" in str(SafetyError(out))


def test_object_specs_and_q0_parsing():
    o = parse_object(["w=0.1", "h=0.12", "m=0.4", "mu_s=0.5", "mu_k=0.3"])
    assert o.true_row() == [0.4, 0.1, 0.12, 0.5, 0.3] and o.shape == "box"
    assert parse_object("wood_block").mass == pytest.approx(0.79)
    with pytest.raises(ValueError, match="--object: unknown preset"):
        parse_object("anvil")
    with pytest.raises(ValueError, match="missing"):
        parse_object("w=0.1,h=0.1")
    with pytest.raises(ValueError, match="mu_k must be a number"):
        parse_object("w=0.1 h=0.1 m=1 mu_s=0.5 mu_k=x")
    assert np.allclose(parse_q0(list(planar_to_ur(HOME, PLAN)), PLAN), HOME)
    with pytest.raises(ValueError, match="--q0"):
        parse_q0([0.0, 0.1], PLAN)
    with pytest.raises(ValueError, match="ur_held"):
        parse_q0([0.5, *HOME, 0.0, 0.0], PLAN)


# ------------------------------------------------------------------ joint map vs UR5e kinematics

UR5E_DH = {"d": [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996], "a": [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0],
           "alpha": [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]}  # Universal Robots' published DH


def ur5e_flange(q: np.ndarray) -> np.ndarray:
    """Flange pose (4x4) in the robot base frame from UR's DH parameters."""
    t = np.eye(4)
    for i in range(6):
        ct, st = math.cos(q[i]), math.sin(q[i])
        ca, sa = math.cos(UR5E_DH["alpha"][i]), math.sin(UR5E_DH["alpha"][i])
        a, d = UR5E_DH["a"][i], UR5E_DH["d"][i]
        t = t @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d],
                          [0, 0, 0, 1]])
    return t


def tray_site_from_ur(q_ur: np.ndarray, cfg) -> np.ndarray:
    """World (x, z) of the tray site: base frame x points against the throw (base pan 0),
    the tool z axis along the throw, the tool y axis along the tray normal."""
    t = ur5e_flange(q_ur)
    world = np.diag([-1.0, -1.0, 1.0])
    p = world @ t[:3, 3] + [0, 0, cfg.robot.stand_height]
    rot = world @ t[:3, :3]
    site = p + rot[:, 2] * cfg.tray.offset[0] + rot[:, 1] * (cfg.tray.offset[1] + cfg.tray.size[2])
    return site[[0, 2]]


@pytest.mark.parametrize("wrist", ["paper", "flipped"])
def test_exported_ur_angles_put_the_tray_where_the_simulation_has_it(wrist):
    cfg = load_env_config(None, [f"env.robot.wrist={wrist}"])
    plan = PlanConfig().for_wrist(wrist)
    geom = ThrowGeometry(cfg, [])
    rng = np.random.default_rng(0)
    q = HOME + rng.uniform(-0.8, 0.8, (20, 3))
    sim = geom.tray_position(q)[:, [0, 2]]
    ur = planar_to_ur(q, plan)
    fk = np.array([tray_site_from_ur(u, cfg) for u in ur])
    assert np.abs(fk - sim).max() < 1e-6
    assert np.allclose(ur_to_planar(ur, plan), q)


def test_the_default_model_is_the_papers_wrist():
    """The paper's home pose maps to its UR angles as they are; the flipped model's wrist, driven
    with the paper's angles, would put the real flange 2 d5 from the model's (docs/planning.md)."""
    assert load_env_config(None).robot.wrist == "paper"
    assert np.allclose(planar_to_ur(HOME, PlanConfig()), [0, -math.pi / 4, math.pi / 2, -math.pi / 4, math.pi / 2, 0])
    flipped = load_env_config(None, ["env.robot.wrist=flipped"])
    sim = ThrowGeometry(flipped, []).tray_position(HOME[None])[0, [0, 2]]
    fk = tray_site_from_ur(planar_to_ur(HOME, PlanConfig().for_wrist("paper")), flipped)
    assert np.linalg.norm(fk - sim) == pytest.approx(2 * flipped.robot.wrist_2_offset, abs=1e-6)
    assert PlanConfig().for_wrist("flipped").ur_offset == [0.0, 0.0, math.pi]
    assert PlanConfig(ur_offset=[0.0, 0.0, 0.1]).for_wrist("flipped").ur_offset == [0.0, 0.0, 0.1]  # set: kept


def test_a_checkpoint_from_before_the_wrist_option_is_the_flipped_model(tmp_path):
    """A run saved before a field existed is read with the value it had, not today's default."""
    import torch

    from np_throw.checkpoint import LEGACY_VALUES
    from np_throw.rollout import Policy

    ck = torch.load(CHECKPOINT, weights_only=False)
    assert Policy(CHECKPOINT).cfg.env.robot.wrist == ck["config"]["env"]["robot"]["wrist"] == "paper"
    for path, key in LEGACY_VALUES:
        section = ck["config"]
        for name in path:
            section = section[name]
        del section[key]
    torch.save(ck, tmp_path / "old.pt")
    old = Policy(tmp_path / "old.pt").cfg
    assert old.env.robot.wrist == "flipped" and old.train.action_dist == "tanh_normal"
    assert old.train.critic_lr is None and old.train.value_norm is False


# ------------------------------------------------------------------ a real plan (shared, small)


@pytest.fixture(scope="module")
def result():
    return plan_throw(CHECKPOINT, (2.0, 0.15), PRESETS["wood_block"], plan=PlanConfig(candidates=6))


def test_plan_simulates_candidates_and_chooses_a_safe_success(result):
    assert len(result.candidates) == 6
    assert all(c.assessed for c in result.candidates)
    assert result.chosen is not None, [str(v) for c in result.candidates for v in c.violations]
    best = result.candidates[result.chosen]
    assert best.success and best.safe
    others = [c for c in result.candidates if c.safe]
    assert best.error == min(c.error for c in others)
    p = best.predicted(result.plan_cfg)
    assert p["max_ee_speed_m_s"] <= 5.0 and p["min_clearance_m"] >= 0.0 and 0 < p["release_time_s"] < 3.2
    assert p["throw_time_s"] <= p["release_time_s"]


def test_exported_stream_is_the_simulated_command(result):
    for c in result.candidates:
        q = ur_to_planar(c.trajectory.q, result.plan_cfg)
        every = int(round(1 / (result.env_cfg.sim.timestep * result.plan_cfg.rate)))
        k = np.arange(1, len(c.sim_time) // every + 1)
        assert np.abs(q[k] - c.q_ref_sim[every * k - 1]).max() < 1e-6
        tr = c.trajectory
        assert np.allclose(np.diff(tr.time), 1 / 500.0)
        assert np.allclose(q[0], c.q0) and np.abs(tr.qd[0]).max() == 0 and np.abs(tr.qd[-1]).max() == 0
        assert np.allclose(tr.q[:, [0, 4, 5]], result.plan_cfg.ur_held)  # held joints


def test_force_lifts_only_the_success_refusal(result):
    far = result.candidates[0]
    far.outcome = {**far.outcome, "success": False}
    strict = PlanConfig(candidates=6)
    geom = ThrowGeometry(result.env_cfg, strict.clearance_pairs)
    assert "success" in {v.limit for v in assess(far, geom, strict)}
    forced = PlanConfig(candidates=6, safety=SafetyConfig(require_success=False))
    assert "success" not in {v.limit for v in assess(far, geom, forced)}
    tight = PlanConfig(candidates=6, safety=SafetyConfig(require_success=False, ee_speed_limit=0.5))
    assert "ee_speed" in {v.limit for v in assess(far, geom, tight)}


def test_export_layout(result, tmp_path):
    assess(result.candidates[result.chosen], ThrowGeometry(result.env_cfg, PLAN.clearance_pairs), result.plan_cfg)
    paths = export(result, tmp_path)
    df = pd.read_csv(paths["csv"])
    assert list(df.columns) == TRAJECTORY_COLUMNS
    z = np.load(paths["npz"])
    assert list(z["columns"]) == TRAJECTORY_COLUMNS and np.allclose(z["data"], df.to_numpy())
    assert z["qdd"].shape == z["q"].shape == (len(df), 6)
    back = read_trajectory(paths["npz"])
    assert np.allclose(back.q, df[[f"q_{i}" for i in range(6)]].to_numpy())
    s = json.loads(paths["summary"].read_text())
    assert s["exported"] and s["target"] == {"r_m": 2.0, "z_m": 0.15} and s["object"]["name"] == "wood_block"
    for key in ("success", "crossing_error_m", "release_time_s", "release_velocity_m_s", "max_ee_speed_m_s",
                "throw_time_s", "min_clearance_m"):
        assert key in s["predicted"]
    assert len(s["config_hash"]) == 16 and s["policy"]["checkpoint"].endswith(Path(SHIPPED_POLICY).name)


def test_export_refuses_when_nothing_passed(result, tmp_path):
    import copy

    refused = copy.copy(result)
    refused.chosen = None
    with pytest.raises(SafetyError, match="export refused"):
        export(refused, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_plot(result, tmp_path):
    from np_throw.planning.throw_figure import plot_throw

    path = plot_throw(result, tmp_path / "throw.png")
    assert path.stat().st_size > 20_000


def test_video_gif(result, tmp_path):
    from np_throw.planning.render import RenderError, frames, render_throw

    try:
        imgs = frames(result, fps=4, width=160, height=90)
    except RenderError as err:
        pytest.skip(f"no offscreen OpenGL here: {err}")
    assert len(imgs) >= 4 and imgs[0].shape == (90, 160, 3)
    assert float(np.mean(imgs[0])) > 10  # lit, not a black frame
    path = render_throw(result, tmp_path / "t.gif", fps=4, width=160, height=90)
    assert path.stat().st_size > 1000
    with pytest.raises(RenderError, match=".mp4 or .gif"):
        render_throw(result, tmp_path / "t.avi")


# ------------------------------------------------------------------ command line


def test_cli_exports_and_exits_zero(tmp_path):
    out = tmp_path / "plan"
    proc = subprocess.run([sys.executable, "-m", "np_throw.plan", "--checkpoint", str(CHECKPOINT), "--target", "2.0",
                           "0.15", "--object", "wood_block", "--candidates", "4", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "trajectory.csv", "trajectory.npz"]
    assert "pass the safety gate" in proc.stdout


def test_cli_refuses_with_the_limit_and_time(tmp_path, capsys):
    out = tmp_path / "plan"
    code = main(["--checkpoint", str(CHECKPOINT), "--target", "2.0", "0.15", "--object", "wood_block",
                 "--candidates", "2", "--out", str(out), "--ee-speed-limit", "0.5"])
    assert code == 1 and sorted(p.name for p in out.iterdir()) == ["summary.json"]  # nothing deployable
    assert json.loads((out / "summary.json").read_text())["exported"] is False
    err = capsys.readouterr().err
    assert "export refused" in err and "ee speed limit" in err and "t = " in err


def test_cli_bad_input_names_the_argument(tmp_path, capsys):
    assert main(["--checkpoint", str(CHECKPOINT), "--target", "2", "1", "--object", "anvil"]) == 2
    assert "--object" in capsys.readouterr().err
    assert main(["--checkpoint", str(tmp_path / "none.pt"), "--target", "2", "1", "--object", "wood_block"]) == 2
    assert "checkpoint not found" in capsys.readouterr().err
    assert main(["--checkpoint", str(CHECKPOINT), "--target", "-1", "1", "--object", "wood_block"]) == 2
    assert "--target" in capsys.readouterr().err


def test_gate_refuses_a_stream_that_does_not_end_at_rest():
    traj = still()
    traj.qd[-1, 2] = 0.5
    (v,) = check_joints(traj, LOOSE)
    assert v.limit == "joint_velocity" and "elbow at the end" in v.where and v.time == pytest.approx(1.0)


def test_each_braked_stream_ends_at_rest_whatever_the_others_do():
    from np_throw.planning.trajectory import upsample

    env_cfg = load_env_config(None)
    q0 = np.repeat(HOME[None], 2, 0)
    actions = np.zeros((2, 4, 3))
    actions[0, 0] = 0.05  # a small move, braked within 1 s
    actions[1] = 1.0  # fast for 0.2 s: still moving after 1 s of braking
    plan = PlanConfig(brake_time=1.0)
    slow, fast = upsample(q0, actions, env_cfg, plan)
    assert np.abs(slow.qd[-1]).max() == 0 and np.abs(slow.qdd[-1]).max() == 0
    assert np.abs(fast.qd[-1]).max() > plan.rest_speed  # still moving: the gate refuses it


def test_a_stream_braked_when_clear_is_still_the_simulated_command():
    """env.task.brake_when_clear: the integrator brakes from the clearance on, at every substep,
    and the exported stream repeats it."""
    res = plan_throw(CHECKPOINT, (2.0, 0.15), PRESETS["wood_block"], plan=PlanConfig(candidates=3),
                     overrides=["env.task.brake_when_clear=true"])
    every = int(round(1 / (res.env_cfg.sim.timestep * res.plan_cfg.rate)))
    for c in res.candidates:
        assert c.outcome["brake_step"] >= 0 and c.outcome["clear"]
        q = ur_to_planar(c.trajectory.q, res.plan_cfg)
        k = np.arange(1, len(c.sim_time) // every + 1)
        assert np.abs(q[k] - c.q_ref_sim[every * k - 1]).max() < 1e-6
        moving = np.abs(c.trajectory.qd).max(1) >= 0.05
        settle = c.trajectory.time[np.nonzero(moving)[0][-1] + 1] - c.outcome["release_time"]
        assert 0 < settle < 0.6  # the braking law at 20 / s, not the policy's own motion
