"""The deployment control loop: move to the start pose, stream ``speedJ`` at the trajectory's
rate on an absolute schedule, stop cleanly, and log commands beside measurements.

Order per control period k (deadline ``t0 + k dt``): wait for the deadline, read the
measured q and qd, log them beside the command sample k, check the tracking error, send
``speedJ(qd_k, a, dt)``. Deadlines are absolute (no drift); a period that starts more than
``deploy.max_late`` late aborts. Any error, a tracking error above
``deploy.max_tracking_error`` and Ctrl-C (KeyboardInterrupt) all take the same stop path:
``speedStop(deploy.stop_deceleration)``, the log written with what was measured so far, the
exception re-raised.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from tqdm import tqdm

from np_throw.deploy.config import DeployConfig
from np_throw.ur5e import N_UR, Trajectory, write_robot_log

SPIN = 0.001  # s; MonotonicClock sleeps until this much before a deadline, then spins


class DeployError(RuntimeError):
    """The run was refused or aborted; the message says why."""


class RefusedBeforeMotion(DeployError):
    """The trajectory was refused before the robot was commanded at all."""


class Robot(Protocol):
    """What the loop needs from a robot (UR joint order, rad, rad/s)."""

    def move_j(self, q: np.ndarray, speed: float, acceleration: float) -> None: ...
    def speed_j(self, qd: np.ndarray, acceleration: float, duration: float) -> None: ...
    def speed_stop(self, deceleration: float) -> None: ...
    def actual_q(self) -> np.ndarray: ...
    def actual_qd(self) -> np.ndarray: ...


class Clock(Protocol):
    """Seconds on a monotonic clock and a wait until an absolute time."""

    def now(self) -> float: ...
    def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    """``time.perf_counter`` with a sleep that spins the last millisecond (period accuracy)."""

    def now(self) -> float:
        """Seconds."""
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        """Return at ``t`` (at once when it has passed)."""
        rest = t - time.perf_counter()
        if rest > SPIN:
            time.sleep(rest - SPIN)
        while time.perf_counter() < t:
            pass


class VirtualClock:
    """A clock that jumps to each deadline (dry runs and tests); ``cost`` s pass per ``now``."""

    def __init__(self, cost: float = 0.0):
        self.t = 0.0
        self.cost = float(cost)

    def now(self) -> float:
        """Seconds."""
        self.t += self.cost
        return self.t

    def sleep_until(self, t: float) -> None:
        """Jump to ``t`` unless already past it."""
        self.t = max(self.t, t)


@dataclass
class StreamResult:
    """How a run ended and what it measured."""

    status: str  # "completed": an abort or Ctrl-C stops the robot, writes the log and re-raises
    samples_sent: int
    log: Path | None
    max_tracking_error: float  # rad
    max_late: float  # s


def stream(traj: Trajectory, robot: Robot, cfg: DeployConfig, clock: Clock | None = None,
           log: str | Path | None = None, progress: bool = False) -> StreamResult:
    """Run ``traj`` on ``robot`` (see the module docstring); raises DeployError when refused or
    aborted (after the stop path), KeyboardInterrupt after stopping on Ctrl-C."""
    cfg.validate()
    clock = clock or MonotonicClock()
    if abs(traj.rate - cfg.rate) > 1e-6 * cfg.rate:
        raise RefusedBeforeMotion(f"--trajectory: sampled at {traj.rate:g} Hz, the loop runs at "
                                  f"deploy.rate {cfg.rate:g} Hz")
    if np.abs(traj.qd[0]).max() > 1e-9 or np.abs(traj.qd[-1]).max() > 1e-2:
        raise RefusedBeforeMotion("--trajectory: must start at rest and end (nearly) at rest")
    dt = 1.0 / cfg.rate
    robot.move_j(traj.q[0], cfg.start_speed, cfg.start_acceleration)
    off = float(np.abs(np.asarray(robot.actual_q()) - traj.q[0]).max())
    if off > cfg.start_tolerance:
        robot.speed_stop(cfg.stop_deceleration)
        raise DeployError(f"start pose not reached: {off:.4f} rad away (deploy.start_tolerance {cfg.start_tolerance})")
    n = len(traj)
    t_log = np.full(n, np.nan)
    q_meas = np.full((n, N_UR), np.nan)
    qd_meas = np.full((n, N_UR), np.nan)
    sent, worst, max_late, status = 0, 0.0, 0.0, "completed"
    t0 = clock.now()
    try:
        for k in tqdm(range(n), desc="streaming", unit="sample", disable=not progress):
            deadline = t0 + k * dt
            clock.sleep_until(deadline)
            start = clock.now()
            late = start - deadline
            max_late = max(max_late, late)
            if late > cfg.max_late:
                raise DeployError(f"control period {k} (t = {k * dt:.3f} s) started {1e3 * late:.1f} ms late "
                                  f"(deploy.max_late {1e3 * cfg.max_late:.1f} ms)")
            q_meas[k] = robot.actual_q()
            qd_meas[k] = robot.actual_qd()
            t_log[k] = start - t0
            err = float(np.abs(q_meas[k] - traj.q[k]).max())
            worst = max(worst, err)
            if err > cfg.max_tracking_error:
                raise DeployError(f"tracking error {err:.3f} rad at t = {k * dt:.3f} s "
                                  f"(deploy.max_tracking_error {cfg.max_tracking_error})")
            robot.speed_j(traj.qd[k], cfg.speedj_acceleration, dt)
            sent += 1
        robot.speed_stop(cfg.stop_deceleration)
    except BaseException as err:
        status = "interrupted" if isinstance(err, KeyboardInterrupt) else f"aborted: {err}"
        try:
            robot.speed_stop(cfg.stop_deceleration)
        finally:
            try:
                _write(log, t_log, traj, q_meas, qd_meas)
            except OSError as werr:  # the stop's reason stays the error; the lost log is a note on it
                err.add_note(f"the log {log} could not be written: {werr}")
        raise
    path = _write(log, t_log, traj, q_meas, qd_meas)
    return StreamResult(status=status, samples_sent=sent, log=path, max_tracking_error=worst, max_late=max_late)


def _write(log: str | Path | None, t: np.ndarray, traj: Trajectory, q_meas: np.ndarray,
           qd_meas: np.ndarray) -> Path | None:
    """Write the measured rows (those that were read) of the run."""
    if log is None:
        return None
    ok = ~np.isnan(t)
    return write_robot_log(log, t[ok], traj.q[ok], traj.qd[ok], q_meas[ok], qd_meas[ok])
