"""Physics: the model, static vs dynamic friction, torque limits, and a throw with no policy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from np_throw.envs import make_env
from np_throw.envs.config import EnvConfig, load_env_config
from np_throw.envs.model import build_model
from np_throw.envs.physics import BatchSim
from np_throw.envs.scripted import THROW_SEGMENTS, run_profile


@pytest.mark.parametrize("wrist, d5_sign", [("paper", -1.0), ("flipped", 1.0)])
def test_model_geometry_matches_ur5e(wrist: str, d5_sign: float) -> None:
    cfg = load_env_config(None, [f"env.robot.wrist={wrist}"])
    m = build_model(cfg)
    assert m.nu == 3 and m.body("upper_arm").mass[0] > 8.0
    import mujoco

    d = mujoco.MjData(m)
    d.qpos[:3] = 0.0  # stretched out along +x
    mujoco.mj_forward(m, d)
    tray = d.site("tray_site").xpos
    r = cfg.robot
    reach = r.upper_arm + r.forearm + r.flange_offset + cfg.tray.offset[0]
    assert abs(tray[0] - reach) < 1e-9
    # the wrist_2 link sits against the tray normal with the paper's wrist, along it with the flipped one
    height = r.stand_height + r.base_height + d5_sign * r.wrist_2_offset + cfg.tray.offset[1] + cfg.tray.size[2]
    assert abs(tray[2] - height) < 1e-9


def tilt_test(mu_s: float, mu_k: float, seconds: float = 2.0, rate: float = 0.4) -> tuple[float, np.ndarray]:
    """Tilt the level tray slowly (front down); return the breakaway tilt (rad) and slide [m] over time."""
    cfg = load_env_config(None, ["env.sim.timestep=0.002"])
    sim = BatchSim(cfg, 1)
    ids = np.array([0])
    sim.set_objects(ids, {"mass": np.array([0.5]), "width": np.array([0.10]), "height": np.array([0.05]),
                          "mu_s": np.array([mu_s]), "mu_k": np.array([mu_k])})
    q0 = np.array([[-0.6, 1.2, -0.6]])
    sim.reset(ids, q0)
    for _ in range(50):  # settle
        sim.step(q0[:, None, :], np.zeros((1, 1, 3)))
    x0 = sim.sensor("object_rel_pos")[0, 0]
    dt, n = cfg.sim.timestep, int(seconds / cfg.sim.timestep)
    slide, tilt = np.zeros(n), np.zeros(n)
    for k in range(n):
        q = q0.copy()
        q[0, 2] += rate * (k + 1) * dt
        qd = np.array([[0.0, 0.0, rate]])
        sim.step(q[:, None, :], qd[:, None, :])
        slide[k] = sim.sensor("object_rel_pos")[0, 0] - x0
        tilt[k] = sim.arm_q[0].sum()
    moved = np.nonzero(slide > 0.003)[0]
    return (float(tilt[moved[0]]) if len(moved) else float("inf")), slide


def test_static_and_dynamic_friction_act_differently() -> None:
    """High mu_s / low mu_k sticks like mu_s, then slides faster than with mu_k = mu_s."""
    brk_mixed, slide_mixed = tilt_test(0.6, 0.2)
    brk_high, slide_high = tilt_test(0.6, 0.6)
    brk_low, _ = tilt_test(0.2, 0.2)
    assert abs(brk_low - np.arctan(0.2)) < 0.1  # breakaway near tan(theta) = mu
    assert abs(brk_mixed - brk_high) < 0.05  # static friction sets breakaway
    assert brk_mixed > brk_low + 0.3
    assert slide_mixed[-1] > 2 * max(slide_high[-1], 0.01)  # kinetic friction sets the slide


def test_torque_limit_is_respected() -> None:
    cfg = load_env_config(None)
    sim = BatchSim(cfg, 2)
    ids = np.arange(2)
    sim.reset(ids, np.array([[-0.785, 1.57, -0.785]] * 2))
    far = np.array([[[0.5, 0.0, 0.5]]] * 2).repeat(5, 1)
    sim.step(far, np.zeros_like(far))
    force = np.asarray(sim.batch.bind("actuator_force"))
    assert (np.abs(force) <= np.asarray(cfg.robot.torque_limit) + 1e-6).all()
    assert np.isclose(np.abs(force[:, 0]), cfg.robot.torque_limit[0]).all()


def test_scripted_throw_throws_a_box_two_metres() -> None:
    env = make_env(num_envs=1, normalize=False)
    out = run_profile(env, THROW_SEGMENTS, 40, q0=torch.tensor(env.base_env.cfg.robot.home),
                      target=torch.tensor([3.0, 0.0]), object=torch.tensor([0.5, 0.1, 0.1, 0.6, 0.6]))
    o = out["outcome"]
    assert o["crossed"].item() == 1 and o["released"].item() == 1
    assert o["num_releases"].item() == 1  # one clean release
    assert o["cross_x"].item() >= 2.0  # landed at least 2 m from the robot base
    assert o["release_vel"][0, 1].item() > 0  # thrown upwards
    assert not out["ended_early"].item()


def test_saturated_joint_moves_like_a_motor_at_its_limit() -> None:
    """The clamped implicit PD must not add damping: same motion as a motor at the limit."""
    import mujoco

    cfg = EnvConfig()
    home = np.asarray(cfg.robot.home)
    kp = np.asarray(cfg.robot.stiffness)

    def shoulder_speed(motor: bool) -> float:
        m = build_model(cfg)
        d = mujoco.MjData(m)
        d.qpos[:3] = home
        d.qpos[4] = -1.0  # object out of the way
        d.ctrl[:] = kp * (home + np.array([0.3, 0.0, 0.0]))  # far target: saturates
        if motor:
            m.actuator_biasprm[0, 1:3] = 0.0
            d.ctrl[0] = cfg.robot.torque_limit[0]
        for _ in range(20):
            mujoco.mj_step(m, d)
        return float(d.qvel[0])

    pd, motor = shoulder_speed(False), shoulder_speed(True)
    assert pd > 0.1 and abs(pd - motor) < 1e-6 * max(1.0, abs(motor))
