"""The throwing environment's configuration: physics, robot, tray, object, target, initial
joints, reward weights and task, with validation beside the fields it checks.

The dataclass defaults are the paper's settings (``configs/paper.yaml`` adds nothing to them);
units are SI (m, kg, s, rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from np_throw.config import (
    ConfigError,
    apply_overrides,
    check,
    check_finite,
    check_range,
    from_dict,
    range_field,
    section_data,
    section_overrides,
    to_dict,
)
from np_throw.envs.effects import parse_effects

PLANAR_JOINTS = ("shoulder_lift", "elbow", "wrist_1")
WRISTS = ("paper", "flipped")  # env.robot.wrist: which side of wrist_1 the wrist_2 link is on
OBJECT_FIELDS = ("mass", "width", "height", "mu_s", "mu_k")  # the object model, in observation order
# The reward terms of np_throw.envs.task, one weight each in RewardConfig (checked below), and the
# ones scaled by the batch's success when reward.scale_penalties_by_success is set
REWARD_TERMS = ("live_thrown", "position_error", "velocity_to_target", "success", "joint_vel", "joint_acc", "jerk",
                "crossing", "landing", "outcome", "throw_progress")
OBJECT_TERMS = ("live_thrown", "position_error", "velocity_to_target", "success")  # per-step terms of the
# object's flight: with task.end_at_rest they stop once the outcome is decided
PENALTY_TERMS = ("joint_vel", "joint_acc", "jerk")
# physical bounds of a configuration (config ranges and the rows of evaluate --configs)
OBJECT_MASS_MAX = 5.0  # kg, the UR5e's payload
OBJECT_HEIGHT_MAX = 0.5  # m
TARGET_R = (0.0, 10.0)  # m, horizontal target distance
TARGET_Z = (0.0, 5.0)  # m, target elevation
REWARD_SETTINGS = ("landing_kernel_a", "outcome_kernel_a", "kernel_a", "scale_penalties_by_success",
                   "scale_penalties_by_success_rate", "after_release_only", "after_decision_only")  # the
# other fields of RewardConfig


@dataclass
class SimConfig:
    """Physics and rates."""

    timestep: float = 1.0 / 1000.0  # s, physics step (see docs/timestep_study.md)
    policy_rate: float = 20.0  # Hz; substeps = 1 / (policy_rate * timestep)
    integrator: str = "implicitfast"  # MuJoCo integrator
    nthread: int = 0  # threads for mujoco.batch (0: all cores)
    slip_speed: float = 0.01  # m/s; tangential contact speed above which mu_k replaces mu_s
    switch_period: float = 0.01  # s; the friction (mu_s / mu_k) switch updates this often: each
    # mujoco.batch call runs the physics steps in between (the largest divisor of the substeps
    # that fits); the command itself is applied every physics step
    impratio: float = 1.0  # MuJoCo friction-to-normal impedance ratio
    noslip_iterations: int = 0  # MuJoCo noslip solver passes (0: off)
    cone: str = "elliptic"  # friction cone: elliptic or pyramidal
    solver: str = "newton"  # MuJoCo constraint solver: newton | cg | pgs
    iterations: int = 100  # its iterations per step (MuJoCo's default)
    tolerance: float = 1e-8  # its early-exit tolerance (MuJoCo's default)
    solref: list[float] = field(default_factory=lambda: [0.01, 1.5])  # object contacts: time constant
    # (s), damping ratio
    solimp: list[float] = field(default_factory=lambda: [0.9, 0.95, 0.001])  # object contact impedance
    contact_gap: float = 0.003  # m; the object counts as on the tray while its lowest point is
    # within this of the tray surface (above it), so micro-separations are not releases
    device: str = "cpu"  # cpu | cuda | cuda:N: where backend warp runs the physics, and the env's output tensors
    backend: str = "batch"  # physics: batch (mujoco.batch on CPU threads) | warp (MuJoCo Warp, the [gpu] extra)
    warp_nconmax: int = 16  # backend warp: contacts allocated per world (an overflow fails that world's step)
    warp_njmax: int = 96  # backend warp: constraint rows allocated per world
    warp_graph: bool = True  # backend warp on CUDA: each physics step is one captured CUDA graph

    @property
    def substeps(self) -> int:
        """Physics steps per policy step."""
        return int(round(1.0 / (self.policy_rate * self.timestep)))

    def validate(self) -> SimConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check(self.timestep > 0, "env.sim.timestep", f"must be > 0, got {self.timestep}")
        check(10.0 <= self.policy_rate <= 40.0, "env.sim.policy_rate",
              f"must be in [10, 40] Hz, got {self.policy_rate}")
        ratio = 1.0 / (self.policy_rate * self.timestep)
        check(abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1, "env.sim.timestep",
              f"policy period 1/{self.policy_rate} s must be a whole number of timesteps ({self.timestep} s)")
        check(self.integrator in ("euler", "implicit", "implicitfast", "rk4"), "env.sim.integrator",
              f"unknown integrator {self.integrator!r}")
        check(self.cone in ("elliptic", "pyramidal"), "env.sim.cone", f"unknown cone {self.cone!r}")
        check(self.solver in ("newton", "cg", "pgs"), "env.sim.solver",
              f"must be newton, cg or pgs, got {self.solver!r}")
        check(self.iterations >= 1, "env.sim.iterations", f"must be >= 1, got {self.iterations}")
        check(self.tolerance >= 0, "env.sim.tolerance", f"must be >= 0, got {self.tolerance}")
        check(self.slip_speed > 0, "env.sim.slip_speed", f"must be > 0, got {self.slip_speed}")
        check(self.switch_period > 0, "env.sim.switch_period", f"must be > 0, got {self.switch_period}")
        check(self.nthread >= 0, "env.sim.nthread", f"must be >= 0, got {self.nthread}")
        check(self.impratio > 0, "env.sim.impratio", f"must be > 0, got {self.impratio}")
        check(self.noslip_iterations >= 0, "env.sim.noslip_iterations", f"must be >= 0, got {self.noslip_iterations}")
        check(len(self.solref) == 2 and all(v > 0 for v in self.solref), "env.sim.solref",
              f"needs a time constant > 0 and a damping ratio > 0, got {self.solref}")
        check(len(self.solimp) == 3 and all(0 < v < 1 for v in self.solimp[:2]) and self.solimp[2] > 0,
              "env.sim.solimp", f"needs dmin, dmax in (0, 1) and a width > 0, got {self.solimp}")
        check(0 <= self.contact_gap <= 0.05, "env.sim.contact_gap", f"must be in [0, 0.05] m, got {self.contact_gap}")
        check(self.device == "cpu" or self.device.startswith("cuda"), "env.sim.device",
              f"must be cpu or cuda[:i], got {self.device!r}")
        check(self.backend in ("batch", "warp"), "env.sim.backend", f"must be batch or warp, got {self.backend!r}")
        if self.backend == "warp":
            check(self.solver != "pgs", "env.sim.solver", "pgs is not in MuJoCo Warp: use newton or cg")
            check(self.noslip_iterations == 0, "env.sim.noslip_iterations",
                  "the noslip solver is not in MuJoCo Warp: use 0")
            check(self.warp_nconmax >= 1 and self.warp_njmax >= 1, "env.sim.warp_nconmax",
                  f"warp_nconmax and warp_njmax must be >= 1, got {self.warp_nconmax}, {self.warp_njmax}")
        return self


@dataclass
class RobotConfig:
    """UR5e planar chain, actuators and command limits."""

    active_joints: list[str] = field(default_factory=lambda: list(PLANAR_JOINTS))
    stand_height: float = 0.88  # m, robot base on its stand
    stand_size: list[float] = range_field(0.2, 0.2)  # m, stand footprint x, y
    base_height: float = 0.1625  # m, DH d1: shoulder axis above the base
    upper_arm: float = 0.425  # m, |a2|
    forearm: float = 0.3922  # m, |a3|
    wrist_2_offset: float = 0.0997  # m, d5 (wrist_1 -> wrist_2, along the tray normal)
    flange_offset: float = 0.0996  # m, d6 (wrist_2 -> flange, along the throw axis)
    link_masses: list[float] = field(
        default_factory=lambda: [3.761, 8.058, 2.846, 1.37, 1.3, 0.365]
    )  # kg, UR order
    link_radius: list[float] = field(
        default_factory=lambda: [0.06, 0.054, 0.04, 0.04]
    )  # m, collision capsule radius: base, upper arm, forearm, wrist
    armature: float = 0.1  # kg m^2, reflected rotor inertia per joint
    stiffness: list[float] = field(default_factory=lambda: [21136.47, 18552.5, 17674.29])
    damping: list[float] = field(default_factory=lambda: [3653.27, 962.81, 602.18])
    torque_limit: list[float] = field(default_factory=lambda: [150.0, 150.0, 28.0])  # N m
    q_limit: list[float] = field(default_factory=lambda: [2 * math.pi] * 3)  # rad, |q|
    qd_limit: float = 3.0  # rad/s
    qdd_limit: float = 40.0  # rad/s^2
    jerk_limit: float = 150.0  # rad/s^3; the action [-1, 1] is scaled by this
    home: list[float] = field(default_factory=lambda: [-math.pi / 4, math.pi / 2, -math.pi / 4])
    wrist: str = "paper"  # paper: the paper's UR5e wrist (UR wrist_2 = +pi/2, wrist_3 = 0), the wrist_1 ->
    # wrist_2 offset d5 against the tray normal; flipped: d5 along it (UR wrist_1 + pi, wrist_2 = -pi/2,
    # wrist_3 = pi; the model of the first shipped policies). docs/planning.md has both maps
    effects: list[dict] = field(default_factory=list)  # model effects found by system identification,
    # applied in order: [{name: delay, params: {delay: 0.02}}, ...] (np_throw.envs.effects)
    actuator_model: str | None = None  # a learned actuator model (.npz) that sysid diagnose wrote when no
    # physical effect explained the logs; applied after the effects (np_throw.envs.actuator_net)

    def validate(self) -> RobotConfig:
        """Raise ConfigError naming the first bad field; return self."""
        joints = self.active_joints
        check(len(joints) >= 1 and len(set(joints)) == len(joints) and set(joints) <= set(PLANAR_JOINTS),
              "env.robot.active_joints", f"must be distinct names from {PLANAR_JOINTS}, got {joints}")
        for name in ("stiffness", "damping", "torque_limit", "q_limit", "home"):
            check(len(getattr(self, name)) == 3, f"env.robot.{name}", "needs one value per planar joint (3)")
        for name in ("stiffness", "damping", "torque_limit", "q_limit"):
            check(all(v > 0 for v in getattr(self, name)), f"env.robot.{name}", "values must be > 0")
        for name in ("qd_limit", "qdd_limit", "jerk_limit", "stand_height", "upper_arm", "forearm"):
            check(getattr(self, name) > 0, f"env.robot.{name}", f"must be > 0, got {getattr(self, name)}")
        check(self.armature >= 0, "env.robot.armature", "must be >= 0")
        check(self.wrist in WRISTS, "env.robot.wrist", f"must be one of {list(WRISTS)}, got {self.wrist!r}")
        for name in ("base_height", "wrist_2_offset", "flange_offset"):
            check(getattr(self, name) > 0, f"env.robot.{name}", f"must be > 0, got {getattr(self, name)}")
        check(len(self.link_masses) == 6 and all(v > 0 for v in self.link_masses), "env.robot.link_masses",
              f"needs 6 masses > 0 kg (UR order), got {self.link_masses}")
        check(len(self.link_radius) == 4 and all(v > 0 for v in self.link_radius), "env.robot.link_radius",
              f"needs 4 radii > 0 m (base, upper arm, forearm, wrist), got {self.link_radius}")
        check(len(self.stand_size) == 2 and all(v > 0 for v in self.stand_size), "env.robot.stand_size",
              f"needs 2 sizes > 0 m, got {self.stand_size}")
        check(all(abs(h) <= lim for h, lim in zip(self.home, self.q_limit, strict=True)), "env.robot.home",
              f"must be within robot.q_limit {self.q_limit}, got {self.home}")
        try:
            parse_effects(self.effects, len(PLANAR_JOINTS))
        except ValueError as err:
            raise ConfigError(f"env.robot.effects: {err}") from None
        check(self.actuator_model is None or Path(self.actuator_model).is_file(), "env.robot.actuator_model",
              f"no such file: {self.actuator_model} (sysid diagnose writes DIR/actuator_model.npz)")
        return self


@dataclass
class TrayConfig:
    """Flat tray at the flange."""

    size: list[float] = field(default_factory=lambda: [0.21, 0.20, 0.01])  # m, x y thickness
    mass: float = 0.4  # kg
    offset: list[float] = field(default_factory=lambda: [0.105, 0.05])  # m, tray centre ahead
    # of the flange along the throw axis, tray bottom above the flange axis
    friction: float = 1.0  # tray's own coefficient; contacts use the object's (priority)

    def validate(self) -> TrayConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check(len(self.size) == 3 and all(v > 0 for v in self.size), "env.tray.size",
              f"needs 3 positive values, got {self.size}")
        check(self.mass > 0, "env.tray.mass", f"must be > 0, got {self.mass}")
        check(len(self.offset) == 2, "env.tray.offset", f"needs 2 values (m), got {self.offset}")
        check(self.friction > 0, "env.tray.friction", f"must be > 0, got {self.friction}")
        return self


@dataclass
class ObjectConfig:
    """Object primitive, Table I ranges and the estimate the policy observes."""

    shape: str = "box"  # box | cylinder (upright; width is the diameter)
    width: list[float] = range_field(0.05, 0.20)  # m, full width in the throwing plane
    height: list[float] = range_field(0.05, 0.25)  # m, full height
    mass: list[float] = range_field(0.1, 1.0)  # kg
    mu_s: list[float] = range_field(0.2, 1.0)  # static friction
    mu_k: list[float] = range_field(0.2, 1.0)  # dynamic friction
    depth: float | None = None  # m, box depth out of plane; None: equal to width
    # Model corrections (found by ``sysid diagnose-throws``; defaults leave the object as given):
    mu_s_scale: float = 1.0  # simulated static friction = scale x the object's mu_s
    mu_k_scale: float = 1.0  # simulated dynamic friction = scale x the object's mu_k
    restitution: float = 0.0  # coefficient of restitution of the object's contacts (0: solref as set)
    drag: float = 0.0  # N s^2 / m^2, quadratic air drag on the object, F = -drag |v| v
    # Estimation noise: the observed value is true + U(-nu, nu) per field (absolute units).
    estimate_noise: dict[str, float] = field(
        default_factory=lambda: {"mass": 0.0, "width": 0.0, "height": 0.0, "mu_s": 0.0, "mu_k": 0.0}
    )

    def validate(self, tray: TrayConfig) -> ObjectConfig:
        """Raise ConfigError naming the first bad field (objects must fit ``tray``); return self."""
        check(self.shape in ("box", "cylinder"), "env.object.shape", f"must be box or cylinder, got {self.shape!r}")
        check(self.mu_s_scale > 0 and self.mu_k_scale > 0, "env.object.mu_s_scale", "friction scales must be > 0")
        check(0 <= self.restitution < 1, "env.object.restitution", f"must be in [0, 1), got {self.restitution}")
        check(self.drag >= 0, "env.object.drag", f"must be >= 0, got {self.drag}")
        check_range(self, "env.object", "width", positive=True, hi=min(tray.size[0], tray.size[1]))
        check_range(self, "env.object", "height", positive=True, hi=OBJECT_HEIGHT_MAX)
        check_range(self, "env.object", "mass", positive=True, hi=OBJECT_MASS_MAX)
        check_range(self, "env.object", "mu_s", lo=0.01, hi=2.0)
        check_range(self, "env.object", "mu_k", lo=0.01, hi=2.0)
        check(self.depth is None or 0 < self.depth <= tray.size[1], "env.object.depth",
              f"must be in (0, tray width {tray.size[1]}], got {self.depth}")
        unknown = set(self.estimate_noise) - set(OBJECT_FIELDS)
        check(not unknown, "env.object.estimate_noise", f"unknown fields {sorted(unknown)}")
        check(all(v >= 0 for v in self.estimate_noise.values()), "env.object.estimate_noise", "values must be >= 0")
        return self


@dataclass
class TargetConfig:
    """Throwing target: horizontal distance r and elevation z in the world frame (floor z=0)."""

    r: list[float] = range_field(1.5, 3.5)  # m
    z: list[float] = range_field(0.0, 2.0)  # m

    def validate(self) -> TargetConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check_range(self, "env.target", "r", lo=TARGET_R[0], hi=TARGET_R[1])
        check_range(self, "env.target", "z", lo=TARGET_Z[0], hi=TARGET_Z[1])
        return self


@dataclass
class InitConfig:
    """Initial joints: q1, q3 = centre + U(-half_range, half_range); the elbow q2 = -(q1 + q3)
    levels the tray."""

    center: list[float] = field(default_factory=lambda: [-math.pi / 4, -math.pi / 4])
    half_range: list[float] = field(default_factory=lambda: [math.pi / 4, math.pi / 4])

    def validate(self, robot: RobotConfig) -> InitConfig:
        """Raise ConfigError naming the first bad field (every start within ``robot.q_limit``); return self."""
        check(len(self.center) == 2 and len(self.half_range) == 2, "env.init",
              "center and half_range need 2 values (q1, q3)")
        check(all(v >= 0 for v in self.half_range), "env.init.half_range", "values must be >= 0")
        lim = robot.q_limit
        reach = [abs(c) + h for c, h in zip(self.center, self.half_range, strict=True)]
        check(reach[0] <= lim[0] and reach[1] <= lim[2] and sum(reach) <= lim[1], "env.init.center",
              f"center +- half_range must keep q1, q3 and the elbow -(q1 + q3) within robot.q_limit {lim}, "
              f"got center {self.center}, half_range {self.half_range}")
        return self


@dataclass
class RewardConfig:
    """Weights of the paper's seven reward terms (keys match the term functions)."""

    live_thrown: float = 10.0
    position_error: float = -1.0
    velocity_to_target: float = 10.0
    success: float = 100.0
    joint_vel: float = -100.0
    joint_acc: float = -0.1
    jerk: float = -0.01
    crossing: float = 0.0  # not in the paper: one-time bonus 2 K(|x_c - r_t|; a) when the
    # object crosses into the basket (0 keeps the paper's reward)
    landing: float = 0.0  # not in the paper: one-time bonus 2 K(|x_c - r_t|; landing_kernel_a) when
    # the object first crosses the basket height, hit or miss (a wide kernel that pays far misses
    # for getting closer; 0 keeps the paper's reward)
    outcome: float = 0.0  # not in the paper: one-time 2 K(error; outcome_kernel_a) in the step the
    # outcome is decided (the crossing, or the episode's end without one: then the closest
    # approach counts), so that every throw is graded by how far it lands from the target
    throw_progress: float = 0.0  # not in the paper: per step, by how much the step brought the
    # object's ballistic landing point (where it would cross its elevation if it flew from here,
    # no drag) nearer the target (m), until the outcome is decided (then its error counts). The
    # steps add up to the start's predicted error minus the final error: a reward linear in the
    # error, paid when the throw is shaped, that oscillating cannot farm
    landing_kernel_a: float = 1.0  # 1/m
    outcome_kernel_a: float = 2.0  # 1/m; 2 K(0.3 m) = 0.84, 2 K(1 m) = 0.27, 2 K(2 m) = 0.04
    kernel_a: float = 4.0  # 1/m, success kernel K(r; a) = 1 / (e^{ar} + e^{-ar})
    scale_penalties_by_success: bool = True  # penalties x batch mean of the success term
    scale_penalties_by_success_rate: bool = False  # not in the paper (with the above false):
    # penalties x the success rate of the recent episodes (about the last 4 x num_envs), so that
    # they grow to full weight as the policy learns to throw instead of holding back the search
    after_release_only: list[str] = field(default_factory=list)  # not in the paper: terms that
    # count only once the object has left the tray (e.g. [velocity_to_target], so that moving
    # the object away from the target in a wind-up costs nothing); [] keeps the paper's reward
    after_decision_only: list[str] = field(default_factory=list)  # not in the paper: terms that count
    # only from the step the outcome is decided on (e.g. the smoothness penalties, so that they
    # teach the arm to stop after the throw without holding back the search for one)

    def validate(self) -> RewardConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check(self.kernel_a > 0, "env.reward.kernel_a", "must be > 0")
        check(self.landing_kernel_a > 0, "env.reward.landing_kernel_a", "must be > 0")
        check(self.outcome_kernel_a > 0, "env.reward.outcome_kernel_a", "must be > 0")
        for name in ("after_release_only", "after_decision_only"):
            bad = [t for t in getattr(self, name) if t not in REWARD_TERMS]
            check(not bad, f"env.reward.{name}", f"unknown reward terms {bad}; known: {list(REWARD_TERMS)}")
        return self

    def weight(self, term: str) -> float:
        """The weight of reward term ``term``."""
        return float(getattr(self, term))


@dataclass
class TaskConfig:
    """Episode, success and observation settings."""

    horizon: int = 64  # policy steps (3.2 s at 20 Hz)
    success_radius: float = 0.25  # m
    action_type: str = "jerk"  # jerk | acceleration | velocity
    obs_history: int = 1  # stacked (q, qd, qdd, last action) frames in the policy obs
    obs_norm_decay: float = 1.0  # the observation normalization's decay (RunningNorm, a
    # VecNormV2). 1.0: mean and variance of every observation since the start of the run. Below
    # 1 each step weighs 1 - decay**(envs x width): torchrl's default 0.9999 covers the last ~4
    # steps at 1024 envs
    end_on_arm_contact: bool = True  # not in the paper: the object touching the robot anywhere
    # but the tray ends the episode like touching the floor (a failed throw). Without it an
    # object that falls back onto the arm and rests there counts as flying and earns the live
    # term every step
    end_at_rest: bool = False  # not in the paper: once the outcome is decided (crossing, object
    # on the floor or on the arm) the object's per-step terms stop and the episode goes on until
    # the arm is at rest (commanded |qd| < rest_speed and |qdd| < rest_acc on every joint), so
    # that bringing the arm to rest is trained; false: it ends when the object lands
    rest_speed: float = 0.05  # rad/s
    rest_acc: float = 1.0  # rad/s^2
    brake_when_clear: bool = False  # not in the paper: the policy acts until the object is clear of
    # the tray (off it for clear_steps whole policy steps); from then on the arm brakes to rest by
    # the law of np_throw.envs.transforms.brake, in every rollout (evaluate, plan, export)
    end_when_clear: bool = False  # training: the episode ends once the object is clear, graded by
    # its ballistic flight from there (exact without drag), so no frames go to the flight and the
    # braking; needs brake_when_clear. Evaluations always simulate the flight (evaluation_config)
    clear_steps: int = 1  # whole policy steps off the tray that make the object clear
    brake_omega: float = 20.0  # 1/s, that braking law j = -(2 w qdd + w^2 qd), at every substep
    thrown_on_arm: bool = True  # the object touching the arm counts as thrown (the paper's flag:
    # no contact with the tray). false: it does not, so an object resting on the arm earns no
    # live term and the exploit above pays nothing without ending the episode on every touch

    def validate(self) -> TaskConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check(self.horizon >= 1, "env.task.horizon", f"must be >= 1, got {self.horizon}")
        check(self.success_radius > 0, "env.task.success_radius", "must be > 0")
        check(self.action_type in ("jerk", "acceleration", "velocity"), "env.task.action_type",
              f"must be jerk, acceleration or velocity, got {self.action_type!r}")
        check(self.obs_history >= 1, "env.task.obs_history", f"must be >= 1, got {self.obs_history}")
        check(self.rest_speed > 0 and self.rest_acc > 0, "env.task.rest_speed", "rest_speed and rest_acc must be > 0")
        check(self.clear_steps >= 1, "env.task.clear_steps", f"must be >= 1, got {self.clear_steps}")
        check(self.brake_omega > 0, "env.task.brake_omega", f"must be > 0, got {self.brake_omega}")
        check(self.action_type == "jerk" or not self.brake_when_clear, "env.task.brake_when_clear",
              "needs env.task.action_type: jerk")
        check(self.brake_when_clear or not self.end_when_clear, "env.task.end_when_clear",
              "needs env.task.brake_when_clear: true (a policy trained to stop at the clearance must not act after it)")
        check(0.0 < self.obs_norm_decay <= 1.0, "env.task.obs_norm_decay",
              f"must be in (0, 1], got {self.obs_norm_decay}")
        return self


@dataclass
class EnvConfig:
    """Everything the throwing environment needs."""

    sim: SimConfig = field(default_factory=SimConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    tray: TrayConfig = field(default_factory=TrayConfig)
    object: ObjectConfig = field(default_factory=ObjectConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    init: InitConfig = field(default_factory=InitConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    task: TaskConfig = field(default_factory=TaskConfig)

    def validate(self) -> EnvConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check_finite(self, "env")
        for part in (self.sim, self.robot, self.tray, self.target, self.reward, self.task):
            part.validate()
        self.object.validate(self.tray)
        self.init.validate(self.robot)
        return self


_WEIGHTS = tuple(f.name for f in fields(RewardConfig) if f.name not in REWARD_SETTINGS)
if _WEIGHTS != REWARD_TERMS or not set(PENALTY_TERMS) <= set(REWARD_TERMS):
    raise ImportError(f"RewardConfig's weights {_WEIGHTS} do not match REWARD_TERMS {REWARD_TERMS}")


def load_env_config(
    cfg: EnvConfig | str | Path | dict[str, Any] | None = None, overrides: list[str] | None = None
) -> EnvConfig:
    """An EnvConfig from an object, a YAML path or whole-config dict (its ``env:`` section), or
    None (the defaults: the paper's); overrides are ``env.key=value`` strings (other sections'
    overrides are left to their owners)."""
    items = section_overrides(overrides, "env")
    if isinstance(cfg, EnvConfig):
        if not items:
            return cfg.validate()
        data = to_dict(cfg)
    else:
        data = section_data(cfg, "env")
    return from_dict(EnvConfig, apply_overrides(data, items), "env.").validate()


def evaluation_config(cfg: EnvConfig) -> EnvConfig:
    """The env an evaluation runs: ``cfg`` with every flight simulated to its real outcome
    (``task.end_when_clear`` off; the arm still brakes once the object is clear)."""
    return load_env_config(cfg, ["env.task.end_when_clear=false"]) if cfg.task.end_when_clear else cfg


CONFIG_FIELDS = {"q0": ("q1", "q2", "q3"), "target": ("r_t", "z_t"), "object": OBJECT_FIELDS}  # a configuration's parts


def config_limits(cfg: EnvConfig) -> dict[str, tuple[float, float]]:
    """The physical range of each configuration field under ``cfg`` (``CONFIG_FIELDS``'s names:
    the robot's joint limits, the target and object bounds above, the tray's width)."""
    q = cfg.robot.q_limit
    tray = min(cfg.tray.size[:2])
    return {"q1": (-q[0], q[0]), "q2": (-q[1], q[1]), "q3": (-q[2], q[2]), "r_t": TARGET_R, "z_t": TARGET_Z,
            "mass": (1e-6, OBJECT_MASS_MAX), "width": (1e-6, tray), "height": (1e-6, OBJECT_HEIGHT_MAX),
            "mu_s": (0.01, 2.0), "mu_k": (0.01, 2.0)}
