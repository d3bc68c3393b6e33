"""Joint command trajectories for the robot: upsampling the policy's jerk, the sim -> UR joint
map, and the exported files (``trajectory.csv`` / ``trajectory.npz``).

The policy's 64 jerk actions are integrated by the same :class:`~np_throw.envs.JerkIntegrator`
as in the simulation, at the simulation's rate, and sampled at the robot rate (500 Hz), so
the exported stream is the command the simulation tracked; a braking tail then brings the
arm to rest. The planar joints (shoulder_lift, elbow, wrist_1) map
to UR joints 1-3 with ``PlanConfig.ur_offset``; base pan, wrist_2 and wrist_3 are held at
``PlanConfig.ur_held``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from np_throw.config import PLANAR_JOINTS, EnvConfig, PlanConfig
from np_throw.envs import JerkIntegrator, make_integrator
from np_throw.envs.transforms import integrate
from np_throw.robot_log import N_UR, TRAJECTORY_COLUMNS

UR_PLANAR = (1, 2, 3)  # UR indices of shoulder_lift, elbow, wrist_1
UR_HELD = (0, 4, 5)  # base pan, wrist_2, wrist_3


@dataclass
class Trajectory:
    """A joint command stream in UR order: time [T] (s), q, qd, qdd, jerk [T, 6]."""

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    jerk: np.ndarray
    derived: bool = False  # qdd and jerk are finite differences of qd (read from a CSV)

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return float(self.time[1] - self.time[0])

    @property
    def rate(self) -> float:
        """Samples per second."""
        return 1.0 / self.dt

    def __len__(self) -> int:
        return len(self.time)


def planar_to_ur(q: np.ndarray, plan: PlanConfig) -> np.ndarray:
    """UR joint angles [..., 6] from planar angles [..., 3] (held joints at ``plan.ur_held``)."""
    q = np.asarray(q, dtype=np.float64)
    out = np.zeros((*q.shape[:-1], N_UR))
    out[..., list(UR_PLANAR)] = q + np.asarray(plan.ur_offset)
    out[..., list(UR_HELD)] = np.asarray(plan.ur_held)
    return out


def ur_to_planar(q_ur: np.ndarray, plan: PlanConfig) -> np.ndarray:
    """Planar angles [..., 3] from UR joint angles [..., 6]."""
    return np.asarray(q_ur, dtype=np.float64)[..., list(UR_PLANAR)] - np.asarray(plan.ur_offset)


def rates_to_ur(x: np.ndarray) -> np.ndarray:
    """Joint rates [..., 3] -> [..., 6] (held joints at rest)."""
    out = np.zeros((*x.shape[:-1], N_UR))
    out[..., list(UR_PLANAR)] = x
    return out


def upsample(q0: np.ndarray, actions: np.ndarray, env_cfg: EnvConfig, plan: PlanConfig,
             active: list[int] | None = None) -> list[Trajectory]:
    """The command streams of normalized actions [N, S, J] from rest at planar joints ``q0``
    [N, 3], sampled at ``plan.rate``, then braked to rest.

    The jerk is integrated exactly as the simulation did (``make_integrator`` at the sim
    timestep, state rounded to float32 at each policy step as in the env), and every
    (sim rate / plan.rate)-th sample is kept, so the exported stream is the simulated command.
    (Integrating at another rate is not equivalent: where qd is clipped at its limit the
    integrator drops the outward acceleration, and that step depends on the rate.) After the
    policy's steps the braking law j = -(2 w qdd + w^2 qd) (``plan.brake_omega``, within the
    jerk limit) runs until every joint is below ``plan.rest_speed``, at most ``plan.brake_time``.
    ``active``: planar indices the actions drive (default ``env_cfg.robot.active_joints``); the
    others hold ``q0``. Samples start at t = 0 (the rest state); joints in UR order.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    if q0.ndim != 2 or q0.shape[1] != 3:
        raise ValueError(f"q0: expected shape (N, 3) planar joint angles, got {q0.shape}")
    active = [PLANAR_JOINTS.index(j) for j in env_cfg.robot.active_joints] if active is None else list(active)
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 3 or a.shape[0] != len(q0) or a.shape[2] != len(active):
        raise ValueError(f"actions: expected shape ({len(q0)}, steps, {len(active)}), got {a.shape}")
    ratio = 1.0 / (env_cfg.sim.timestep * plan.rate)
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ValueError(f"plan.rate {plan.rate} Hz must divide the simulation rate {1 / env_cfg.sim.timestep:g} Hz "
                         "(set plan.sim_timestep)")
    every = int(round(ratio))
    integ = make_integrator(env_cfg, active)
    n, j = len(q0), len(active)
    x = torch.zeros(n, 3, j, dtype=torch.float64)
    x[:, 0] = torch.as_tensor(q0[:, active])
    chunks = [torch.cat([x, torch.zeros(n, 1, j, dtype=torch.float64)], 1)[:, None]]  # t = 0: at rest
    for u in (torch.as_tensor(a).clamp(-1, 1) * integ.scale).unbind(1):
        cmd = integrate(x, u, integ.dt, integ.n_sub, integ.qd_limit, integ.qdd_limit, integ.action_type)
        chunks.append(cmd)
        x = cmd[:, -1, :3].float().double()  # the env keeps its command (and so its state) in float32
    chunks += _brake(x, integ, plan)
    full_rate = torch.cat(chunks, 1)
    cmd = full_rate[:, ::every]
    # one more sample, exactly at rest for each stream that braked, judged at the full rate (the
    # others repeat their last sample: a stream still moving at its end is refused by the gate)
    braked = full_rate[:, -1, 1].abs().amax(-1) < plan.rest_speed
    last = cmd[:, -1:].clone()
    last[braked, :, 1:] = 0.0
    cmd = torch.cat([cmd, last], 1).numpy()  # [N, T, 4, J]
    full = np.zeros((n, cmd.shape[1], 4, 3))
    full[:, :, 0] = q0[:, None]
    full[..., active] = cmd
    time = np.arange(cmd.shape[1]) / plan.rate
    return [Trajectory(time=time, q=planar_to_ur(f[:, 0], plan), qd=rates_to_ur(f[:, 1]),
                       qdd=rates_to_ur(f[:, 2]), jerk=rates_to_ur(f[:, 3])) for f in full]


def _brake(x: torch.Tensor, integ: JerkIntegrator, plan: PlanConfig) -> list[torch.Tensor]:
    """Substep commands [N, 1, 4, J] that bring states x [N, 3, J] (nearly) to rest (see ``upsample``)."""
    out = []
    w = plan.brake_omega
    for _ in range(int(round(plan.brake_time / integ.dt))):
        qd, qdd = x[:, 1], x[:, 2]
        if float(qd.abs().max()) < plan.rest_speed and float(qdd.abs().max()) < plan.rest_speed * w:
            break
        u = (-(2 * w * qdd + w**2 * qd)).clamp(-integ.jerk_limit, integ.jerk_limit)
        cmd = integrate(x, u, integ.dt, 1, integ.qd_limit, integ.qdd_limit, "jerk")
        out.append(cmd)
        x = cmd[:, -1, :3]
    return out


def write_trajectory(traj: Trajectory, out: str | Path) -> tuple[Path, Path]:
    """Write ``out/trajectory.csv`` (TRAJECTORY_COLUMNS) and ``out/trajectory.npz`` (the same
    columns as arrays, plus qdd and jerk [T, 6])."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = np.concatenate([traj.time[:, None], traj.q, traj.qd], axis=1)
    csv = out / "trajectory.csv"
    pd.DataFrame(data, columns=TRAJECTORY_COLUMNS).to_csv(csv, index=False, float_format="%.10g")
    npz = out / "trajectory.npz"
    np.savez(npz, columns=np.array(TRAJECTORY_COLUMNS), data=data, time=traj.time, q=traj.q, qd=traj.qd,
             qdd=traj.qdd, jerk=traj.jerk)
    return csv, npz


def read_trajectory(path: str | Path) -> Trajectory:
    """A trajectory from ``trajectory.csv`` or ``.npz``; when the file has no qdd and jerk (CSV)
    they are forward differences (the acceleration a speedJ stream asks for between samples)
    and ``derived`` is set. Errors name the file and what is wrong with it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"trajectory file not found: {path}")
    if path.suffix == ".npz":
        with np.load(path) as z:
            missing = [k for k in ("time", "q", "qd") if k not in z.files]
            if missing:
                raise ValueError(f"{path}: missing arrays {missing}")
            time, q, qd = z["time"], z["q"], z["qd"]
            qdd = z["qdd"] if "qdd" in z.files else None
            jerk = z["jerk"] if "jerk" in z.files else None
    else:
        df = pd.read_csv(path)
        missing = [c for c in TRAJECTORY_COLUMNS if c not in df.columns]
        if missing:
            raise ValueError(f"{path}: missing columns {missing} (need {TRAJECTORY_COLUMNS})")
        time = df["time"].to_numpy(np.float64)
        q = df[[f"q_{i}" for i in range(N_UR)]].to_numpy(np.float64)
        qd = df[[f"qd_{i}" for i in range(N_UR)]].to_numpy(np.float64)
        qdd = jerk = None
    if len(time) < 2 or q.shape != (len(time), N_UR) or qd.shape != (len(time), N_UR):
        raise ValueError(f"{path}: need at least 2 samples of time, q [T, 6] and qd [T, 6]")
    if not (np.isfinite(time).all() and np.isfinite(q).all() and np.isfinite(qd).all()):
        raise ValueError(f"{path}: contains NaN or inf")
    step = np.diff(time)
    if (step <= 0).any() or np.ptp(step) > 1e-6 * max(step.mean(), 1e-12) + 1e-9:
        raise ValueError(f"{path}: time must increase at a constant rate")
    derived = qdd is None
    if qdd is None:
        qdd = np.vstack([np.diff(qd, axis=0) / step[:, None], np.zeros((1, qd.shape[1]))])
    if jerk is None:
        jerk = np.vstack([np.diff(qdd, axis=0) / step[:, None], np.zeros((1, qd.shape[1]))])
    return Trajectory(time=time, q=q, qd=qd, qdd=qdd, jerk=jerk, derived=derived)
