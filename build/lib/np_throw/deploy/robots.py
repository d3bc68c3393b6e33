"""Robot interfaces for the deployment loop: a UR through ur_rtde, and a simulated one.

``UrRtdeRobot`` adapts ur_rtde's ``RTDEControlInterface`` (moveJ, speedJ, speedStop,
stopScript) and ``RTDEReceiveInterface`` (getActualQ, getActualQd); ``connect(ip)`` opens both
(``pip install -e ".[robot]"`` installs ``ur-rtde``). ``SimulatedRobot`` follows speedJ the
way the controller does at its simplest (joint velocity ramps towards the target at the
given acceleration, position integrates it), for ``--dry-run``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from np_throw.ur5e import N_UR


def _vec(name: str, v: Any) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (N_UR,) or not np.isfinite(a).all():
        raise ValueError(f"{name}: expected {N_UR} finite joint values, got {v!r}")
    return a


class UrRtdeRobot:
    """ur_rtde's control and receive interfaces behind the loop's Robot protocol."""

    def __init__(self, control: Any, receive: Any):
        self.control = control
        self.receive = receive

    def move_j(self, q: np.ndarray, speed: float, acceleration: float) -> None:
        """Blocking joint move (moveJ)."""
        if not self.control.moveJ(_vec("q", q).tolist(), float(speed), float(acceleration)):
            raise RuntimeError("moveJ to the start pose was rejected by the controller")

    def speed_j(self, qd: np.ndarray, acceleration: float, duration: float) -> None:
        """Joint velocity command (speedJ)."""
        if self.control.speedJ(_vec("qd", qd).tolist(), float(acceleration), float(duration)) is False:
            raise RuntimeError("speedJ was rejected by the controller")

    def speed_stop(self, deceleration: float) -> None:
        """Leave speed mode, decelerating (speedStop)."""
        self.control.speedStop(float(deceleration))

    def actual_q(self) -> np.ndarray:
        """Measured joint positions (rad)."""
        return np.asarray(self.receive.getActualQ(), dtype=np.float64)

    def actual_qd(self) -> np.ndarray:
        """Measured joint velocities (rad/s)."""
        return np.asarray(self.receive.getActualQd(), dtype=np.float64)

    def close(self) -> None:
        """Stop the control script and disconnect both interfaces."""
        try:
            self.control.stopScript()
        finally:
            for iface in (self.control, self.receive):
                if hasattr(iface, "disconnect"):
                    iface.disconnect()


def connect(ip: str, rate: float) -> UrRtdeRobot:
    """Open ur_rtde's control and receive interfaces to the robot at ``ip`` at ``rate`` Hz."""
    try:
        from rtde_control import RTDEControlInterface
        from rtde_receive import RTDEReceiveInterface
    except ImportError as err:
        raise ImportError('ur_rtde is not installed: pip install -e ".[robot]" (or pip install ur-rtde)') from err
    control = RTDEControlInterface(ip, rate)
    receive = RTDEReceiveInterface(ip, rate)
    return UrRtdeRobot(control, receive)


class SimulatedRobot:
    """A robot that follows speedJ: qd ramps to the target at ``acceleration``, q integrates it.
    ``step`` seconds pass per speedJ call (one control period)."""

    def __init__(self, q0: np.ndarray, step: float):
        self.q = _vec("q0", q0).copy()
        self.qd = np.zeros(N_UR)
        self.step = float(step)
        self.stopped = False

    def move_j(self, q: np.ndarray, speed: float, acceleration: float) -> None:
        """Arrive at ``q`` at rest."""
        self.q = _vec("q", q).copy()
        self.qd[:] = 0.0

    def speed_j(self, qd: np.ndarray, acceleration: float, duration: float) -> None:
        """One control period towards the target velocity."""
        target = _vec("qd", qd)
        dv = np.clip(target - self.qd, -acceleration * self.step, acceleration * self.step)
        new = self.qd + dv
        self.q = self.q + 0.5 * (self.qd + new) * self.step
        self.qd = new

    def speed_stop(self, deceleration: float) -> None:
        """Decelerate to rest."""
        while np.abs(self.qd).max() > 0:
            self.speed_j(np.zeros(N_UR), deceleration, self.step)
        self.stopped = True

    def actual_q(self) -> np.ndarray:
        """Simulated joint positions."""
        return self.q.copy()

    def actual_qd(self) -> np.ndarray:
        """Simulated joint velocities."""
        return self.qd.copy()

    def close(self) -> None:
        """Nothing to release."""
