"""Deployment's configuration (``deploy:``): streaming a trajectory to a UR with ur_rtde."""

from __future__ import annotations

from dataclasses import dataclass, field

from np_throw.config import check, check_finite
from np_throw.envs.config import RobotConfig


@dataclass
class DeployConfig:
    """``python -m np_throw.deploy``: streaming a trajectory to a UR with ur_rtde's speedJ."""

    rate: float = 500.0  # Hz, control loop (must equal the trajectory's rate)
    speedj_acceleration: float = field(default_factory=lambda: RobotConfig().qdd_limit)  # rad/s^2, speedJ
    start_speed: float = 0.3  # rad/s, moveJ to the start pose
    start_acceleration: float = 0.5  # rad/s^2, moveJ to the start pose
    start_tolerance: float = 0.01  # rad, measured start pose vs the trajectory's first sample
    stop_deceleration: float = 10.0  # rad/s^2, speedStop at the end and on any error
    max_tracking_error: float = 0.2  # rad, abort when |q_meas - q_cmd| exceeds this on any joint
    max_late: float = 0.01  # s, abort when a control period starts this late
    derived_accel_slack: float = 0.01  # relative slack on the acceleration limit when the accelerations
    # are finite differences of the velocity column (a CSV trajectory: qd sampled from a jerk-limited
    # stream differs from the integrator's qdd by up to jerk * dt / 2)

    def validate(self) -> DeployConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check_finite(self, "deploy")
        for name in ("rate", "speedj_acceleration", "start_speed", "start_acceleration", "start_tolerance",
                     "stop_deceleration", "max_tracking_error", "max_late", "derived_accel_slack"):
            check(getattr(self, name) > 0, f"deploy.{name}", f"must be > 0, got {getattr(self, name)}")
        return self
