"""The safety gate: what must hold before a throw is exported to the robot.

A trajectory is refused when it exceeds a joint position, velocity or acceleration limit,
is not continuous (a q step beyond the integral of qd, or drift from it), does not end at
rest, exceeds the end-effector speed limit, brings tray, object or arm closer to the stand or
the floor than ``min_clearance``, or is not predicted to succeed (unless ``require_success`` is off,
as ``plan --force`` does). Each refusal is a :class:`Violation` naming the limit, the joint
or geom pair, the value, the bound and the first time it is broken.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from np_throw.planning.config import SafetyConfig
from np_throw.planning.geometry import ClearanceTrace
from np_throw.ur5e import UR_JOINTS, Trajectory

LIMITS = ("joint_position", "joint_velocity", "joint_acceleration", "continuity", "ee_speed", "clearance", "success")
UNITS = {"joint_position": "rad", "joint_velocity": "rad/s", "joint_acceleration": "rad/s^2", "continuity": "rad",
         "ee_speed": "m/s", "clearance": "m", "success": "m"}


@dataclass
class Violation:
    """One broken limit: which, where (joint, pair, ...), the worst value, the bound, and the
    first time (s) it was broken."""

    limit: str
    where: str
    value: float
    bound: float
    time: float

    def __str__(self) -> str:
        u = UNITS[self.limit]
        if self.limit == "clearance":
            return (f"clearance: {self.where} comes within {self.value:.3f} {u} (limit {self.bound:.3f} {u}) "
                    f"at t = {self.time:.3f} s")
        if self.limit == "success":
            return f"success: not predicted to succeed ({self.where}, error {self.value:.3f} {u})"
        if self.limit == "continuity":
            return (f"continuity: {self.where} moves {self.value:.4f} {u} more than its velocity integrates to "
                    f"(limit {self.bound:.4f} {u}) at t = {self.time:.3f} s")
        return (f"{self.limit.replace('_', ' ')} limit: {self.where} reaches {self.value:.3f} {u} "
                f"(limit {self.bound:.3f} {u}), first exceeded at t = {self.time:.3f} s")

    def as_dict(self) -> dict[str, float | str]:
        """Plain dict (for JSON)."""
        return asdict(self)


class SafetyError(RuntimeError):
    """Export refused: the message lists every violation."""

    def __init__(self, violations: list[Violation]):
        self.violations = list(violations)
        super().__init__("export refused:\n  " + "\n  ".join(str(v) for v in self.violations))


def _exceed(limit: str, time: np.ndarray, values: np.ndarray, bound: np.ndarray | float, tol: float,
            names: tuple[str, ...]) -> list[Violation]:
    """Per column of ``values`` [T, C]: a Violation when |value| > bound (1 + tol)."""
    vals = np.abs(np.asarray(values, dtype=np.float64)).reshape(len(time), -1)
    bound = np.broadcast_to(np.asarray(bound, dtype=np.float64), (vals.shape[1],))
    out = []
    for c in range(vals.shape[1]):
        over = vals[:, c] > bound[c] * (1.0 + tol)
        if over.any():
            out.append(Violation(limit, names[c], float(vals[:, c].max()), float(bound[c]),
                                 float(time[int(np.argmax(over))])))
    return out


def check_joints(traj: Trajectory, safety: SafetyConfig, accel_tolerance: float | None = None) -> list[Violation]:
    """Joint position, velocity and acceleration limits over the whole stream (UR order), its
    continuity (``check_continuity``) and the stream ending at rest (``end_speed``). The limits
    are exact up to ``safety.tolerance`` (float rounding); ``accel_tolerance`` widens only the
    acceleration check, for accelerations estimated by finite differences."""
    t, tol = traj.time, safety.tolerance
    acc_tol = tol if accel_tolerance is None else max(tol, accel_tolerance)
    end = _exceed("joint_velocity", t[-1:], traj.qd[-1:], safety.end_speed, 0.0,
                  tuple(f"{j} at the end (not at rest)" for j in UR_JOINTS))
    return (_exceed("joint_position", t, traj.q, np.asarray(safety.q_limit), tol, UR_JOINTS)
            + _exceed("joint_velocity", t, traj.qd, safety.qd_limit, tol, UR_JOINTS)
            + _exceed("joint_acceleration", t, traj.qdd, safety.qdd_limit, acc_tol, UR_JOINTS)
            + check_continuity(traj, safety) + end)


def check_continuity(traj: Trajectory, safety: SafetyConfig) -> list[Violation]:
    """Positions against the trapezoidal integral of the velocities (speedJ follows qd): each
    row's step within ``safety.continuity_tolerance`` (a jump, a spike, a hand-edited row), and the
    whole stream within ``safety.drift_tolerance`` of q0 + the integral (small steps adding up)."""
    dt = np.diff(traj.time)[:, None]
    step = dt * 0.5 * (traj.qd[1:] + traj.qd[:-1])
    gap = np.diff(traj.q, axis=0) - step
    drift = traj.q[1:] - traj.q[0] - np.cumsum(step, axis=0)
    return (_exceed("continuity", traj.time[1:], gap, safety.continuity_tolerance, 0.0, UR_JOINTS)
            + _exceed("continuity", traj.time[1:], drift, safety.drift_tolerance, 0.0,
                      tuple(f"{j} (drift over the stream)" for j in UR_JOINTS)))


def check_ee_speed(time: np.ndarray, speed: np.ndarray, safety: SafetyConfig, source: str) -> list[Violation]:
    """End-effector speed [T] (m/s) against ``ee_speed_limit``; ``source`` says whose speed."""
    return _exceed("ee_speed", np.asarray(time), np.asarray(speed)[:, None], safety.ee_speed_limit, 0.0,
                   (f"{source} end-effector speed",))


def check_clearance(trace: ClearanceTrace, safety: SafetyConfig) -> list[Violation]:
    """Least distance to the stand and floor against ``min_clearance``."""
    low = trace.distance < safety.min_clearance
    if not low.any():
        return []
    k0 = int(np.argmax(low))
    d, _, pair = trace.min()
    return [Violation("clearance", pair, d, safety.min_clearance, float(trace.time[k0]))]


def check_success(success: bool, error: float, crossed: bool, safety: SafetyConfig) -> list[Violation]:
    """A Violation when the throw is not predicted to succeed and success is required."""
    if success or not safety.require_success:
        return []
    why = "lands outside the basket" if crossed else "never crosses the basket height"
    return [Violation("success", why, float(error), 0.0, float("nan"))]


def gate(traj: Trajectory, safety: SafetyConfig, *, ee_speeds: dict[str, tuple[np.ndarray, np.ndarray]],
         clearance: ClearanceTrace | None, success: bool, error: float, crossed: bool) -> list[Violation]:
    """Every violation of ``traj`` and its predicted throw; empty means export is allowed.

    ee_speeds: source name -> (time [T], speed [T]) (e.g. the commanded stream and the
    simulation); clearance: the trace of :meth:`~np_throw.planning.geometry.ThrowGeometry.clearance`.
    """
    out = check_joints(traj, safety)
    for source, (t, v) in ee_speeds.items():
        out += check_ee_speed(t, v, safety, source)
    if clearance is not None:
        out += check_clearance(clearance, safety)
    out += check_success(success, error, crossed, safety)
    return out
