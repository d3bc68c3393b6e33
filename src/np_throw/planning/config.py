"""Planning's configuration (``plan:``): candidates, the robot stream, the sim -> UR joint map and
the safety gate's limits (``plan.safety``)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from np_throw.config import check, check_finite
from np_throw.envs.config import RobotConfig
from np_throw.ur5e import WRIST_MAPS

MAX_CANDIDATES = 4096  # plan.candidates: more is a typo (each is an env of one batched simulation)


@dataclass
class SafetyConfig:
    """Limits the safety gate checks before a trajectory is exported (UR joint order); the
    joint limits default to the UR5e values of RobotConfig."""

    q_limit: list[float] = field(default_factory=lambda: [2 * math.pi] * 6)  # rad, |q| per UR joint
    qd_limit: float = field(default_factory=lambda: RobotConfig().qd_limit)  # rad/s, every joint
    qdd_limit: float = field(default_factory=lambda: RobotConfig().qdd_limit)  # rad/s^2, every joint
    ee_speed_limit: float = 5.0  # m/s, tray-site speed (commanded and simulated)
    min_clearance: float = 0.0  # m, least distance of tray, object and arm to the stand and floor
    require_success: bool = True  # refuse throws not predicted to succeed (plan --force lifts it)
    tolerance: float = 1e-6  # relative slack on the joint limits (float rounding: the integrator clips at them)
    continuity_tolerance: float = 1e-4  # rad; a row's q step may differ from the integral of its qd by
    # this much (an exported 500 Hz stream: ~1e-6, the CSV's rounding)
    drift_tolerance: float = 1e-3  # rad; and q may drift this far from q0 + the integral of qd over the
    # whole stream (an exported stream: ~8e-6)
    end_speed: float = 0.01  # rad/s; the stream must end slower than this on every joint (at rest)

    def validate(self) -> SafetyConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check_finite(self, "plan.safety")
        check(len(self.q_limit) == 6 and all(v > 0 for v in self.q_limit), "plan.safety.q_limit",
               f"needs 6 positive values (UR joints), got {self.q_limit}")
        for name in ("qd_limit", "qdd_limit", "ee_speed_limit"):
            check(getattr(self, name) > 0, f"plan.safety.{name}", f"must be > 0, got {getattr(self, name)}")
        check(self.tolerance >= 0, "plan.safety.tolerance", f"must be >= 0, got {self.tolerance}")
        check(self.end_speed > 0, "plan.safety.end_speed", f"must be > 0, got {self.end_speed}")
        check(self.continuity_tolerance > 0, "plan.safety.continuity_tolerance",
              f"must be > 0, got {self.continuity_tolerance}")
        check(self.drift_tolerance > 0, "plan.safety.drift_tolerance", f"must be > 0, got {self.drift_tolerance}")
        return self


@dataclass
class PlanConfig:
    """``python -m np_throw.plan``: candidates, the robot stream and the sim -> UR joint map."""

    candidates: int = 64  # random level-tray initial configurations tried (paper: 64)
    seed: int = 0  # seed of the candidates' draw
    rate: float = 500.0  # Hz, exported command stream (UR5e RTDE maximum)
    sim_timestep: float | None = 0.001  # s, physics step of the predicted throw (None: the checkpoint's)
    motion_threshold: float = 1e-3  # rad/s; the throw time runs from the first commanded joint speed
    # above this to the release
    brake_omega: float = 8.0  # 1/s, braking law j = -(2 w qdd + w^2 qd) after the policy's steps
    brake_time: float = 2.0  # s, longest braking tail
    rest_speed: float = 1e-3  # rad/s, braking ends when every joint is slower than this
    # UR joint angle = sim angle + ur_offset for shoulder_lift, elbow, wrist_1; base pan, wrist_2 and
    # wrist_3 are held at ur_held. Unset (null), they are the map of the model's wrist
    # (env.robot.wrist, np_throw.ur5e.WRIST_MAPS), which puts a real UR5e's wrist where the model
    # has it: see docs/planning.md.
    ur_offset: list[float] | None = None  # rad
    ur_held: list[float] | None = None  # rad
    clearance_pairs: list[str] = field(default_factory=lambda: [
        "tray", "object", "upper_arm_geom", "forearm_geom", "wrist_1_geom", "wrist_2_geom"])  # geoms
    # checked against the stand and the floor (the object against the floor only until release)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def validate(self) -> PlanConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check_finite(self, "plan")
        check(1 <= self.candidates <= MAX_CANDIDATES, "plan.candidates",
              f"must be in [1, {MAX_CANDIDATES}], got {self.candidates}")
        check(self.rate > 0, "plan.rate", f"must be > 0, got {self.rate}")
        check(self.sim_timestep is None or self.sim_timestep > 0, "plan.sim_timestep",
               f"must be > 0 or null, got {self.sim_timestep}")
        for name in ("brake_omega", "brake_time", "rest_speed", "motion_threshold"):
            check(getattr(self, name) > 0, f"plan.{name}", f"must be > 0, got {getattr(self, name)}")
        for name in ("ur_offset", "ur_held"):
            v = getattr(self, name)
            check(v is None or len(v) == 3, f"plan.{name}", f"needs 3 values or null, got {v}")
        self.safety.validate()
        return self

    def for_wrist(self, wrist: str) -> PlanConfig:
        """This config with an unset joint map filled in with that of the model's ``wrist``
        (``env.robot.wrist``)."""
        offset, held = WRIST_MAPS[wrist]
        return dataclasses.replace(self, ur_offset=list(offset) if self.ur_offset is None else self.ur_offset,
                                   ur_held=list(held) if self.ur_held is None else self.ur_held)
