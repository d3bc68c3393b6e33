"""Measured logs prepared for simulation: references on the physics grid, samples to compare.

UR joint angles map to the planar model's with ``PlanConfig.ur_offset`` (the same map that
``plan`` exports with; the default, the paper's wrist, maps the paper's own logs as they are).
The commanded positions and velocities of a log are interpolated onto the physics grid by
cubic Hermite interpolation, which reproduces a constant-jerk segment (the policy's
commands between two 20 Hz rows) exactly and a 500 Hz stream to well below encoder
resolution. The simulation starts at the first measured state and is compared with the
measurements at the logged (jittered) times, interpolating between physics steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from np_throw.envs.effects import Effect
from np_throw.planning.config import PlanConfig
from np_throw.sysid.arm import ArmSim
from np_throw.sysid.logs import LogError, RobotLog
from np_throw.ur5e import UR_HELD, UR_PLANAR, WRIST_MAPS, joint_map, ur_to_planar

WRIST_TOLERANCE = 0.5  # rad: a logged wrist_2 this far from the map's is on the other side


def hermite(t: np.ndarray, q: np.ndarray, qd: np.ndarray, t_new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite interpolation of samples (t [n], q, qd [n, J]) at t_new [m] (held outside)."""
    t_new = np.clip(t_new, t[0], t[-1])
    i = np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, len(t) - 2)
    h = (t[i + 1] - t[i])[:, None]
    s = ((t_new - t[i])[:, None]) / h
    q0, q1, v0, v1 = q[i], q[i + 1], qd[i] * h, qd[i + 1] * h
    s2, s3 = s * s, s * s * s
    pos = (2 * s3 - 3 * s2 + 1) * q0 + (s3 - 2 * s2 + s) * v0 + (-2 * s3 + 3 * s2) * q1 + (s3 - s2) * v1
    vel = ((6 * s2 - 6 * s) * q0 + (3 * s2 - 4 * s + 1) * v0 + (-6 * s2 + 6 * s) * q1 + (3 * s2 - 2 * s) * v1) / h
    return pos, vel


def check_wrist(logs: list[RobotLog], plan: PlanConfig) -> None:
    """Raise LogError when a log's wrist_2 is not where the joint map holds it: the planar
    model would then put the wrist on the wrong side of wrist_1 and fit the wrong arm. The
    message names the file, the angles and the override that maps the log. (Base pan and
    wrist_3 turn about axes that leave the planar dynamics alone; they are not checked.)"""
    w2 = UR_HELD.index(4)  # wrist_2's place among the held joints
    held = joint_map(plan)[1][w2]
    for log in logs:
        v = float(np.median(log.q_meas[:, 4]))
        if abs(np.angle(np.exp(1j * (v - held)))) <= WRIST_TOLERANCE:
            continue
        match = [name for name, (_, h) in WRIST_MAPS.items()
                 if abs(np.angle(np.exp(1j * (v - h[w2])))) <= WRIST_TOLERANCE]
        fix = (f"env.robot.wrist={match[0]} (the {match[0]} wrist's map)" if match
               else f"plan.ur_held=[0,{v:.4f},0] with the matching plan.ur_offset")
        raise LogError(f"{log.path}: wrist_2 is logged at {v:+.3f} rad but the joint map holds it at {held:+.3f} rad "
                       f"(plan.ur_held): the log's wrist is on the other side of wrist_1; run with {fix}")


@dataclass
class Dataset:
    """Logs [L] on one physics grid: references [L, K, 3], samples [L, n, 3] with a mask."""

    logs: list[RobotLog]
    dt: float
    q_ref: np.ndarray
    qd_ref: np.ndarray
    q0: np.ndarray
    qd0: np.ndarray
    sample_pos: np.ndarray  # [L, n] fractional physics-step index of each logged sample
    mask: np.ndarray  # [L, n] bool, valid samples
    q_meas: np.ndarray  # [L, n, 3]
    qd_meas: np.ndarray
    q_cmd: np.ndarray  # [L, n, 3] commanded, at the samples
    qd_cmd: np.ndarray
    t: np.ndarray  # [L, n] s since the log's start

    @classmethod
    def of(cls, logs: list[RobotLog], dt: float, plan: PlanConfig | None = None) -> Dataset:
        """Prepare ``logs`` for a simulator with physics step ``dt`` (UR -> planar map of ``plan``)."""
        if not logs:
            raise ValueError("no logs given")
        plan = plan or PlanConfig()
        check_wrist(logs, plan)

        def pq(x: np.ndarray) -> np.ndarray:
            return ur_to_planar(x, plan)

        def pqd(x: np.ndarray) -> np.ndarray:
            return x[:, list(UR_PLANAR)]

        steps = [int(np.ceil(log.duration / dt)) + 1 for log in logs]
        k, n = max(steps), max(len(log.time) for log in logs)
        L = len(logs)
        q_ref, qd_ref = np.zeros((L, k, 3)), np.zeros((L, k, 3))
        pos, mask = np.zeros((L, n)), np.zeros((L, n), dtype=bool)
        qm, qdm, qc, qdc = (np.zeros((L, n, 3)) for _ in range(4))
        tt = np.zeros((L, n))
        for i, log in enumerate(logs):
            t = log.time - log.time[0]
            grid = np.arange(k) * dt
            q_ref[i], qd_ref[i] = hermite(t, pq(log.q_cmd), pqd(log.qd_cmd), grid)
            qd_ref[i, steps[i]:] = 0.0
            m = len(t)
            pos[i, :m], mask[i, 1:m] = t / dt, True
            qm[i, :m], qdm[i, :m] = pq(log.q_meas), pqd(log.qd_meas)
            qc[i, :m], qdc[i, :m] = pq(log.q_cmd), pqd(log.qd_cmd)
            tt[i, :m] = t
        q0 = np.stack([pq(log.q_meas)[0] for log in logs])
        qd0 = np.stack([pqd(log.qd_meas)[0] for log in logs])
        return cls(logs, dt, q_ref, qd_ref, q0, qd0, pos, mask, qm, qdm, qc, qdc, tt)

    def subset(self, idx: list[int]) -> Dataset:
        """The logs ``idx`` only (same grid)."""
        a = np.asarray(idx, dtype=int)
        return Dataset([self.logs[i] for i in a], self.dt, self.q_ref[a], self.qd_ref[a], self.q0[a],
                       self.qd0[a], self.sample_pos[a], self.mask[a], self.q_meas[a], self.qd_meas[a],
                       self.q_cmd[a], self.qd_cmd[a], self.t[a])

    def __len__(self) -> int:
        return len(self.logs)

    def simulate(self, sim: ArmSim, effects: list[tuple[Effect, np.ndarray]],
                 num_sets: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Simulate every log under ``num_sets`` parameter sets at once.

        ``effects``: (effect, parameters [num_sets, k] or [k]). Returns q, qd at the logged
        samples, [num_sets, L, n, 3].
        """
        L = len(self)
        tile = (num_sets, 1, 1, 1)
        q_ref = np.tile(self.q_ref[None], tile).reshape(num_sets * L, *self.q_ref.shape[1:])
        qd_ref = np.tile(self.qd_ref[None], tile).reshape(num_sets * L, *self.qd_ref.shape[1:])
        q0 = np.tile(self.q0, (num_sets, 1))
        qd0 = np.tile(self.qd0, (num_sets, 1))
        per_sim = []
        for eff, p in effects:
            p = np.broadcast_to(np.asarray(p, dtype=np.float64), (num_sets, eff.size(3)))
            per_sim.append((eff, np.repeat(p, L, axis=0)))
        qs, qds = sim.simulate(q_ref, qd_ref, q0, qd0, per_sim)
        states_q = np.concatenate([q0[:, None], qs], axis=1)  # index k: state at k dt
        states_qd = np.concatenate([qd0[:, None], qds], axis=1)
        pos = np.tile(self.sample_pos, (num_sets, 1))
        i0 = np.clip(np.floor(pos).astype(int), 0, states_q.shape[1] - 2)
        f = np.clip(pos - i0, 0.0, 1.0)[..., None]
        rows = np.arange(num_sets * L)[:, None]
        q = states_q[rows, i0] * (1 - f) + states_q[rows, i0 + 1] * f
        qd = states_qd[rows, i0] * (1 - f) + states_qd[rows, i0 + 1] * f
        shape = (num_sets, L, *self.q_meas.shape[1:])
        return q.reshape(shape), qd.reshape(shape)

    def errors(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Simulated minus measured, [..., L, n, 3], zero at masked samples."""
        m = self.mask[..., None]
        return (q - self.q_meas) * m, (qd - self.qd_meas) * m

    def residual_rows(self, idx: list[int]) -> np.ndarray:
        """Which rows of ``residual_vector`` belong to the logs ``idx`` (bool [m]): with them, the
        residual of ``subset(idx)`` (in the same order)."""
        keep = np.isin(np.nonzero(self.mask)[0], idx)
        return np.tile(np.repeat(keep, 3), 2)

    def residual_vector(self, q: np.ndarray, qd: np.ndarray, pos_scale: float, vel_scale: float) -> np.ndarray:
        """Normalized residuals of the valid samples, [m, num_sets] (the least-squares residual)."""
        eq, eqd = self.errors(q, qd)
        sel = self.mask
        r = np.concatenate([eq[:, sel] / pos_scale, eqd[:, sel] / vel_scale], axis=1)  # [P, 2 n_valid, 3]
        return r.reshape(r.shape[0], -1).T
