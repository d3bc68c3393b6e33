"""The robot's command stream of a planned throw: the policy's jerk upsampled, then braked to rest.

The policy's 64 jerk actions are integrated by the same :class:`~np_throw.envs.JerkIntegrator`
as in the simulation, at the simulation's rate, and sampled at the robot rate (500 Hz), so
the exported stream is the command the simulation tracked; a braking tail then brings the
arm to rest. The joint map and the file formats are in :mod:`np_throw.ur5e`.
"""

from __future__ import annotations

import numpy as np
import torch

from np_throw.envs import JerkIntegrator, make_integrator
from np_throw.envs.config import PLANAR_JOINTS, EnvConfig
from np_throw.envs.scripted import brake
from np_throw.envs.transforms import integrate
from np_throw.planning.config import PlanConfig
from np_throw.ur5e import Trajectory, planar_to_ur, rates_to_ur


def upsample(q0: np.ndarray, actions: np.ndarray, env_cfg: EnvConfig, plan: PlanConfig,
             active: list[int] | None = None, brake_from: np.ndarray | None = None) -> list[Trajectory]:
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
    others hold ``q0``. ``brake_from`` [N]: the policy step from which each stream's integrator
    brakes instead (``env.task.brake_when_clear``; run_episodes's ``brake_step``, -1: never).
    Samples start at t = 0 (the rest state); joints in UR order.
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
    start = torch.full((n,), -1) if brake_from is None else torch.from_numpy(np.array(brake_from, dtype=np.int64))
    if start.shape != (n,):
        raise ValueError(f"brake_from: expected shape ({n},), got {tuple(start.shape)}")
    for k, u in enumerate((torch.as_tensor(a).clamp(-1, 1) * integ.scale).unbind(1)):
        braking = (start >= 0) & (k >= start) if integ.brake_omega is not None else None
        cmd = integrate(x, u, integ.dt, integ.n_sub, integ.qd_limit, integ.qdd_limit, integ.action_type,
                        braking, integ.brake_omega or 0.0, integ.jerk_limit)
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
        u = brake(qd, qdd, integ.jerk_limit, w) * integ.jerk_limit
        cmd = integrate(x, u, integ.dt, 1, integ.qd_limit, integ.qdd_limit, "jerk")
        out.append(cmd)
        x = cmd[:, -1, :3]
    return out
