"""Excitation trajectories for actuator identification, and synthetic "measured" logs.

Each trajectory moves the three planar joints (shoulder_lift, elbow, wrist_1) back and
forth around a centre near the home pose through rest-to-rest minimum-jerk segments
(s = 10 tau^3 - 15 tau^4 + 6 tau^5) with random amplitudes and durations, so one set
covers slow and fast motion, direction reversals and several arm configurations. Each
segment is slowed down until its peak velocity, acceleration and jerk stay within
``limit_fraction`` of the robot's velocity and acceleration limits and of
``sysid.excite.jerk_limit``, and trajectories whose arm or tray would touch
the stand or the floor are drawn again. The other three UR joints hold the home pose.

``simulate_logs`` runs the command streams through the arm model (with optional injected
effects, for testing the diagnosis) into the logs a hardware recording would hold, at
``syn.log_rate`` (written by ``sysid excite --simulate``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from np_throw.envs.config import EnvConfig
from np_throw.planning.config import PlanConfig
from np_throw.sysid.arm import ArmSim, EffectList
from np_throw.sysid.config import ExciteConfig, SyntheticConfig
from np_throw.sysid.dataset import hermite
from np_throw.sysid.logs import RobotLog
from np_throw.ur5e import planar_to_ur, rates_to_ur

MAX_DRAWS = 50  # attempts per trajectory to avoid touching the stand or floor


@dataclass
class Stream:
    """A command stream of the planar joints: time [K], q, qd, qdd, jerk [K, 3]."""

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    jerk: np.ndarray

    def ur(self, plan: PlanConfig) -> tuple[np.ndarray, ...]:
        """q, qd, qdd, jerk [K, 6] in UR joint order and angles (the other joints held)."""
        return (planar_to_ur(self.q, plan), *(rates_to_ur(x) for x in (self.qd, self.qdd, self.jerk)))


def min_jerk(delta: float, duration: float, tau: np.ndarray) -> tuple[np.ndarray, ...]:
    """Offset, velocity, acceleration and jerk of a rest-to-rest minimum-jerk move of ``delta``
    over ``duration`` at normalized times ``tau`` in [0, 1]."""
    T = duration
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
    ddds = (60 - 360 * tau + 360 * tau**2) / T**3
    return delta * s, delta * ds, delta * dds, delta * ddds


def _segment_time(delta: float, t_draw: float, cfg: EnvConfig, ex: ExciteConfig) -> float:
    """The drawn duration, stretched so peak speed, acceleration and jerk respect the limits."""
    f, r = ex.limit_fraction, cfg.robot
    d = abs(delta)
    return max(t_draw, 1.875 * d / (f * r.qd_limit), math.sqrt(5.7735 * d / (f * r.qdd_limit)),
               (60.0 * d / (f * ex.jerk_limit)) ** (1 / 3))


def _joint_profile(rng: np.random.Generator, centre: float, t: np.ndarray, cfg: EnvConfig,
                   ex: ExciteConfig) -> tuple[np.ndarray, ...]:
    out = [np.full_like(t, centre), *(np.zeros_like(t) for _ in range(3))]
    t0, here, sign = 0.0, centre, 1.0 if rng.random() < 0.5 else -1.0
    while t0 < t[-1]:
        target = centre + sign * rng.uniform(*ex.amplitude)
        delta = target - here
        dur = _segment_time(delta, rng.uniform(*ex.segment_time), cfg, ex)
        sel = (t >= t0) & (t < t0 + dur)
        parts = min_jerk(delta, dur, (t[sel] - t0) / dur)
        out[0][sel] = here + parts[0]
        for k in range(1, 4):
            out[k][sel] = parts[k]
        out[0][t >= t0 + dur] = target
        t0, here, sign = t0 + dur, target, -sign
    return tuple(out)


def excitation(cfg: EnvConfig, ex: ExciteConfig, sim: ArmSim | None = None) -> list[Stream]:
    """``ex.num_trajectories`` command streams at ``ex.rate`` Hz (seeded by ``ex.seed``)."""
    rng = np.random.default_rng(ex.seed)
    sim = sim or ArmSim(cfg)
    n = int(round(ex.duration * ex.rate)) + 1
    t = np.arange(n) / ex.rate
    home = np.asarray(cfg.robot.home, dtype=float)
    streams = []
    for _ in range(ex.num_trajectories):
        for _draw in range(MAX_DRAWS):
            q, qd, qdd, jerk = (np.zeros((n, 3)) for _ in range(4))
            for j in range(3):
                centre = home[j] + rng.uniform(-ex.centre_spread, ex.centre_spread)
                q[:, j], qd[:, j], qdd[:, j], jerk[:, j] = _joint_profile(rng, centre, t, cfg, ex)
            stream = Stream(t, q, qd, qdd, jerk)
            if not _touches(sim, stream):
                break
        else:
            raise RuntimeError(f"no collision-free excitation found in {MAX_DRAWS} draws; "
                               "reduce sysid.excite.amplitude or centre_spread")
        streams.append(stream)
    return streams


def _touches(sim: ArmSim, s: Stream) -> bool:
    grid = np.arange(int(s.time[-1] / sim.dt) + 1) * sim.dt
    q, qd = hermite(s.time, s.q, s.qd, grid)
    return bool(sim.hits_environment(q[None], qd[None], q[:1])[0])


def simulate_logs(streams: list[Stream], sim: ArmSim, syn: SyntheticConfig, effects: EffectList = (),
                  names: list[str] | None = None, plan: PlanConfig | None = None) -> list[RobotLog]:
    """What the robot would log at ``syn.log_rate`` Hz (jittered times, noisy measurements, UR
    joints mapped by ``plan``) when executing ``streams`` on the arm model with ``effects``."""
    rng = np.random.default_rng(syn.seed)
    plan = plan or PlanConfig()
    k = max(int(np.ceil(s.time[-1] / sim.dt)) + 1 for s in streams)
    grid = np.arange(k) * sim.dt
    refs = [hermite(s.time, s.q, s.qd, grid) for s in streams]
    q_ref = np.stack([r[0] for r in refs])
    qd_ref = np.stack([r[1] for r in refs])
    q0 = q_ref[:, 0].copy()
    qs, qds = sim.simulate(q_ref, qd_ref, q0, np.zeros_like(q0), list(effects))
    logs = []
    for i, s in enumerate(streams):
        n = int(np.floor(s.time[-1] * syn.log_rate)) + 1
        t = np.arange(n) / syn.log_rate
        t[1:-1] += rng.uniform(-syn.jitter, syn.jitter, n - 2)
        states_q = np.concatenate([q0[i][None], qs[i]])
        states_qd = np.concatenate([np.zeros((1, 3)), qds[i]])
        tk = np.arange(k + 1) * sim.dt
        q_meas = planar_to_ur(np.stack([np.interp(t, tk, states_q[:, j]) for j in range(3)], axis=1), plan)
        qd_meas = rates_to_ur(np.stack([np.interp(t, tk, states_qd[:, j]) for j in range(3)], axis=1))
        q_meas += rng.normal(0.0, syn.noise_q, q_meas.shape)
        qd_meas += rng.normal(0.0, syn.noise_qd, qd_meas.shape)
        q_cmd, qd_cmd = hermite(s.time, s.q, s.qd, t)
        jerk = np.stack([np.interp(t, s.time, s.jerk[:, u]) for u in range(3)], axis=1)
        q_cmd, qd_cmd, jerk = planar_to_ur(q_cmd, plan), rates_to_ur(qd_cmd), rates_to_ur(jerk)
        name = names[i] if names else f"synthetic_{i:02d}"
        logs.append(RobotLog(name, t, q_meas, qd_meas, q_cmd, qd_cmd, jerk))
    return logs
