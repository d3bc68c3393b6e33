"""Typed configuration: dataclasses loaded from YAML, with validation that names the field.

Every value the environment uses lives here; ``configs/paper.yaml`` holds the paper's
settings and is also what ``load_config(None)`` returns. Units are SI (m, kg, s, rad).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"
PLANAR_JOINTS = ("shoulder_lift", "elbow", "wrist_1")
REWARD_TERMS = ("live_thrown", "position_error", "velocity_to_target", "success", "joint_vel", "joint_acc", "jerk",
                "crossing", "landing")  # the weights of RewardConfig, one per term of np_throw.envs.task


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of range; the message names it."""


def _range(lo: float, hi: float) -> list[float]:
    return field(default_factory=lambda: [lo, hi])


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
    solref: list[float] = field(default_factory=lambda: [0.01, 1.5])  # object contacts: time constant
    # (s), damping ratio
    solimp: list[float] = field(default_factory=lambda: [0.9, 0.95, 0.001])  # object contact impedance
    contact_gap: float = 0.003  # m; the object counts as on the tray while its lowest point is
    # within this of the tray surface (above it), so micro-separations are not releases
    device: str = "cpu"  # torch device for the env's tensors

    @property
    def substeps(self) -> int:
        """Physics steps per policy step."""
        return int(round(1.0 / (self.policy_rate * self.timestep)))


@dataclass
class RobotConfig:
    """UR5e planar chain, actuators and command limits."""

    active_joints: list[str] = field(default_factory=lambda: list(PLANAR_JOINTS))
    stand_height: float = 0.88  # m, robot base on its stand
    stand_size: list[float] = _range(0.2, 0.2)  # m, stand footprint x, y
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
    effects: list[dict] = field(default_factory=list)  # model effects found by system identification,
    # applied in order: [{name: delay, params: {delay: 0.02}}, ...] (np_throw.sysid.effects)


@dataclass
class TrayConfig:
    """Flat tray at the flange."""

    size: list[float] = field(default_factory=lambda: [0.21, 0.20, 0.01])  # m, x y thickness
    mass: float = 0.4  # kg
    offset: list[float] = field(default_factory=lambda: [0.105, 0.05])  # m, tray centre ahead
    # of the flange along the throw axis, tray bottom above the flange axis
    friction: float = 1.0  # tray's own coefficient; contacts use the object's (priority)


@dataclass
class ObjectConfig:
    """Object primitive, Table I ranges and the estimate the policy observes."""

    shape: str = "box"  # box | cylinder (upright; width is the diameter)
    width: list[float] = _range(0.05, 0.20)  # m, full width in the throwing plane
    height: list[float] = _range(0.05, 0.25)  # m, full height
    mass: list[float] = _range(0.1, 1.0)  # kg
    mu_s: list[float] = _range(0.2, 1.0)  # static friction
    mu_k: list[float] = _range(0.2, 1.0)  # dynamic friction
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


@dataclass
class TargetConfig:
    """Throwing target: horizontal distance r and elevation z in the world frame (floor z=0)."""

    r: list[float] = _range(1.5, 3.5)  # m
    z: list[float] = _range(0.0, 2.0)  # m


@dataclass
class InitConfig:
    """Initial joints: q1, q3 = centre + U(-half_range, half_range); the elbow q2 = -(q1 + q3)
    levels the tray."""

    center: list[float] = field(default_factory=lambda: [-math.pi / 4, -math.pi / 4])
    half_range: list[float] = field(default_factory=lambda: [math.pi / 4, math.pi / 4])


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
    landing_kernel_a: float = 1.0  # 1/m
    kernel_a: float = 4.0  # 1/m, success kernel K(r; a) = 1 / (e^{ar} + e^{-ar})
    scale_penalties_by_success: bool = True  # penalties x batch mean of the success term
    after_release_only: list[str] = field(default_factory=list)  # not in the paper: terms that
    # count only once the object has left the tray (e.g. [velocity_to_target], so that moving
    # the object away from the target in a wind-up costs nothing); [] keeps the paper's reward

    def validate(self) -> RewardConfig:
        """Raise ConfigError naming the first bad field; return self."""
        _check(self.kernel_a > 0, "reward.kernel_a", "must be > 0")
        _check(self.landing_kernel_a > 0, "reward.landing_kernel_a", "must be > 0")
        bad = [t for t in self.after_release_only if t not in REWARD_TERMS]
        _check(not bad, "reward.after_release_only", f"unknown reward terms {bad}; known: {list(REWARD_TERMS)}")
        return self


@dataclass
class TaskConfig:
    """Episode, success and observation settings."""

    horizon: int = 64  # policy steps (3.2 s at 20 Hz)
    success_radius: float = 0.25  # m
    action_type: str = "jerk"  # jerk | acceleration | velocity
    obs_history: int = 1  # stacked (q, qd, qdd, last action) frames in the policy obs
    obs_norm_decay: float = 1.0  # the observation normalization's decay (RunningNorm, a
    # VecNormV2). 1.0: mean and variance of every observation since the start of the run. Below
    # 1 each step weighs 1 - decay**(envs x width): torchrl's default 0.9999 (runs 1-25 of
    # docs/training.md) covers the last ~4 steps at 1024 envs and swings with the phase of the
    # episodes in flight (run 25)
    end_on_arm_contact: bool = True  # not in the paper: the object touching the robot anywhere
    # but the tray ends the episode like touching the floor (a failed throw). Without it an
    # object that falls back onto the arm and rests there counts as flying and earns the live
    # term every step (training seed 1 of configs/cpu.yaml learned only that, docs/training.md)
    thrown_on_arm: bool = True  # the object touching the arm counts as thrown (the paper's flag:
    # no contact with the tray). false: it does not, so an object resting on the arm earns no
    # live term and the exploit above pays nothing without ending the episode on every touch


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
        validate_env_config(self)
        return self


def _check(cond: bool, name: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{name}: {msg}")


def _check_range(
    cfg: Any, section: str, name: str, lo: float | None = None, hi: float | None = None,
    positive: bool = False,
) -> None:
    vals = getattr(cfg, name)
    full = f"{section}.{name}"
    _check(isinstance(vals, (list, tuple)) and len(vals) == 2, full, f"expected [low, high], got {vals!r}")
    a, b = float(vals[0]), float(vals[1])
    _check(math.isfinite(a) and math.isfinite(b), full, f"values must be finite, got {vals!r}")
    _check(a <= b, full, f"low {a} > high {b}")
    if positive:
        _check(a > 0, full, f"must be > 0, got {a}")
    if lo is not None:
        _check(a >= lo, full, f"must be >= {lo}, got {a}")
    if hi is not None:
        _check(b <= hi, full, f"must be <= {hi}, got {b}")


def validate_env_config(cfg: EnvConfig) -> None:
    """Check ranges and consistency; the error names the field."""
    s, r, t, o = cfg.sim, cfg.robot, cfg.tray, cfg.object
    _check(s.timestep > 0, "sim.timestep", f"must be > 0, got {s.timestep}")
    _check(10.0 <= s.policy_rate <= 40.0, "sim.policy_rate", f"must be in [10, 40] Hz, got {s.policy_rate}")
    ratio = 1.0 / (s.policy_rate * s.timestep)
    _check(
        abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1,
        "sim.timestep",
        f"policy period 1/{s.policy_rate} s must be a whole number of timesteps ({s.timestep} s)",
    )
    _check(s.integrator in ("euler", "implicit", "implicitfast", "rk4"), "sim.integrator",
           f"unknown integrator {s.integrator!r}")
    _check(s.cone in ("elliptic", "pyramidal"), "sim.cone", f"unknown cone {s.cone!r}")
    _check(s.slip_speed > 0, "sim.slip_speed", f"must be > 0, got {s.slip_speed}")
    _check(s.switch_period > 0, "sim.switch_period", f"must be > 0, got {s.switch_period}")
    _check(s.nthread >= 0, "sim.nthread", f"must be >= 0, got {s.nthread}")
    joints = r.active_joints
    _check(len(joints) >= 1 and len(set(joints)) == len(joints) and set(joints) <= set(PLANAR_JOINTS),
           "robot.active_joints", f"must be distinct names from {PLANAR_JOINTS}, got {joints}")
    for name in ("stiffness", "damping", "torque_limit", "q_limit", "home"):
        _check(len(getattr(r, name)) == 3, f"robot.{name}", "needs one value per planar joint (3)")
    for name in ("stiffness", "damping", "torque_limit", "q_limit"):
        _check(all(v > 0 for v in getattr(r, name)), f"robot.{name}", "values must be > 0")
    for name in ("qd_limit", "qdd_limit", "jerk_limit", "stand_height", "upper_arm", "forearm"):
        _check(getattr(r, name) > 0, f"robot.{name}", f"must be > 0, got {getattr(r, name)}")
    _check(r.armature >= 0, "robot.armature", "must be >= 0")
    from np_throw.sysid.effects import parse_effects  # here: the effect library imports nothing of ours

    try:
        parse_effects(r.effects, len(PLANAR_JOINTS))
    except ValueError as err:
        raise ConfigError(f"robot.effects: {err}") from None
    _check(len(t.size) == 3 and all(v > 0 for v in t.size), "tray.size", f"needs 3 positive values, got {t.size}")
    _check(t.mass > 0, "tray.mass", f"must be > 0, got {t.mass}")
    _check(o.shape in ("box", "cylinder"), "object.shape", f"must be box or cylinder, got {o.shape!r}")
    _check(o.mu_s_scale > 0 and o.mu_k_scale > 0, "object.mu_s_scale", "friction scales must be > 0")
    _check(0 <= o.restitution < 1, "object.restitution", f"must be in [0, 1), got {o.restitution}")
    _check(o.drag >= 0, "object.drag", f"must be >= 0, got {o.drag}")
    _check_range(o, "object", "width", positive=True, hi=min(t.size[0], t.size[1]))
    _check_range(o, "object", "height", positive=True)
    _check_range(o, "object", "mass", positive=True)
    _check_range(o, "object", "mu_s", lo=0.01, hi=2.0)
    _check_range(o, "object", "mu_k", lo=0.01, hi=2.0)
    _check(o.depth is None or 0 < o.depth <= t.size[1], "object.depth",
           f"must be in (0, tray width {t.size[1]}], got {o.depth}")
    unknown = set(o.estimate_noise) - {"mass", "width", "height", "mu_s", "mu_k"}
    _check(not unknown, "object.estimate_noise", f"unknown fields {sorted(unknown)}")
    _check(all(v >= 0 for v in o.estimate_noise.values()), "object.estimate_noise", "values must be >= 0")
    _check_range(cfg.target, "target", "r", lo=0.0, hi=10.0)
    _check_range(cfg.target, "target", "z", lo=0.0, hi=5.0)
    i = cfg.init
    _check(len(i.center) == 2 and len(i.half_range) == 2, "init", "center and half_range need 2 values (q1, q3)")
    _check(all(v >= 0 for v in i.half_range), "init.half_range", "values must be >= 0")
    k = cfg.task
    _check(k.horizon >= 1, "task.horizon", f"must be >= 1, got {k.horizon}")
    _check(k.success_radius > 0, "task.success_radius", "must be > 0")
    _check(k.action_type in ("jerk", "acceleration", "velocity"), "task.action_type",
           f"must be jerk, acceleration or velocity, got {k.action_type!r}")
    _check(k.obs_history >= 1, "task.obs_history", f"must be >= 1, got {k.obs_history}")
    _check(0.0 < k.obs_norm_decay <= 1.0, "task.obs_norm_decay", f"must be in (0, 1], got {k.obs_norm_decay}")
    cfg.reward.validate()


# ---------------------------------------------------------------- loading


def _resolve_type(tp: Any) -> Any:
    """Strip Optional / union wrappers to the dataclass type, if any."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def from_dict(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a nested dict; unknown keys raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{prefix or 'config'}: unknown keys {sorted(unknown)} (known: {sorted(names)})")
    kwargs = {}
    for key, value in data.items():
        tp = _resolve_type(hints[key])
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            kwargs[key] = from_dict(tp, value or {}, f"{prefix}{key}.")
        else:
            kwargs[key] = _coerce(tp, value, f"{prefix}{key}")
    return cls(**kwargs)


def _coerce(tp: Any, value: Any, name: str) -> Any:
    """Convert YAML scalars to the field's type (PyYAML reads ``3e-4`` as a string)."""
    if value is None:
        return None
    try:
        if tp is float:
            return float(value)
        if tp is int:
            if isinstance(value, bool) or float(value) != int(float(value)):
                raise ValueError
            return int(float(value))
        if tp is bool:
            if not isinstance(value, bool):
                raise ValueError
            return value
        if typing.get_origin(tp) is list:
            (inner,) = typing.get_args(tp) or (Any,)
            if not isinstance(value, (list, tuple)):
                raise ValueError
            if dataclasses.is_dataclass(inner):
                return [from_dict(inner, v, f"{name}[{i}].") for i, v in enumerate(value)]
            return [_coerce(inner, v, name) for v in value]
        if typing.get_origin(tp) is dict and not isinstance(value, dict):
            raise ValueError
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected {getattr(tp, '__name__', tp)}, got {value!r}") from None
    return value


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict of a config dataclass (for saving beside a run)."""
    return dataclasses.asdict(cfg)


def parse_override(item: str) -> tuple[list[str], Any]:
    """Split ``a.b.c=value`` into the key path and a YAML-parsed value."""
    if "=" not in item:
        raise ConfigError(f"override {item!r}: expected key=value")
    key, raw = item.split("=", 1)
    return key.strip().split("."), yaml.safe_load(raw)


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Set ``key.path=value`` items into a nested dict (in place, returned)."""
    for item in overrides:
        path, value = parse_override(item)
        node = data
        for part in path[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {part} is not a section")
        node[path[-1]] = value
    return data


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Load a YAML mapping; a clear error when the file is missing or malformed."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    with p.open() as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be a mapping")
    return data


def load_env_config(
    cfg: EnvConfig | str | Path | dict[str, Any] | None = None, overrides: list[str] | None = None
) -> EnvConfig:
    """An EnvConfig from an object, a YAML path (its ``env:`` section or the whole file),
    a dict, or None (``configs/paper.yaml``); overrides are ``key=value`` strings."""
    if isinstance(cfg, EnvConfig):
        if overrides:
            data = apply_overrides(to_dict(cfg), overrides)
            return from_dict(EnvConfig, data).validate()
        return cfg.validate()
    if cfg is None:
        cfg = CONFIG_DIR / "paper.yaml"
    data = cfg if isinstance(cfg, dict) else read_yaml(cfg)
    data = dict(data.get("env", data))
    data = apply_overrides(data, list(overrides or []))
    return from_dict(EnvConfig, data).validate()


# ---------------------------------------------------------------- training


@dataclass
class RewardStage:
    """A change of reward weights during training: from ``frames`` trained frames on, the
    fields in ``set`` replace those of ``env.reward`` (stages apply in order, each on top of
    the earlier ones)."""

    frames: int = 0  # trained frames at which the stage starts
    set: dict[str, Any] = field(default_factory=dict)  # RewardConfig fields, e.g. {live_thrown: 0.0}

    def validate(self, name: str = "train.reward_schedule") -> RewardStage:
        """Raise ConfigError on a negative frame count or an unknown / ill-typed reward field."""
        _check(int(self.frames) >= 0, f"{name}.frames", f"must be >= 0, got {self.frames}")
        _check(isinstance(self.set, dict) and bool(self.set), f"{name}.set",
               f"must be a non-empty mapping of env.reward fields, got {self.set!r}")
        from_dict(RewardConfig, dict(self.set), f"{name}.set.").validate()  # unknown keys / bad types raise
        return self


def staged_reward(base: RewardConfig, schedule: list[RewardStage], frames: int) -> tuple[RewardConfig, int]:
    """The reward config in force after ``frames`` trained frames, and how many stages apply."""
    data, k = to_dict(base), 0
    for stage in schedule:
        if frames >= stage.frames:
            data.update(stage.set)
            k += 1
    return from_dict(RewardConfig, data, "env.reward.").validate(), k


@dataclass
class TrainConfig:
    """PPO settings (paper: rl-games PPO; see configs/paper.yaml)."""

    num_envs: int = 1024  # parallel simulations
    horizon: int = 64  # steps per env per iteration (frames per batch = num_envs * horizon)
    total_frames: int = 20_000_000  # env steps to train for
    max_wall_time_s: float | None = None  # also stop after the iteration that reaches this much
    # training time (wall_time_s in progress.csv, kept across --resume); None: frames only
    actor_hidden: list[int] = field(default_factory=lambda: [256, 256, 128])  # GELU MLP widths
    critic_hidden: list[int] = field(default_factory=lambda: [256, 256, 128])
    init_log_std: float = 0.0  # state-independent log std of the Gaussian before the tanh
    lr: float = 1e-3  # Adam learning rate (start)
    lr_schedule: str = "adaptive"  # adaptive (KL-driven, as rl-games) | fixed
    kl_target: float = 0.008  # adaptive schedule: lr / 1.5 above 2x, x 1.5 below 0.5x
    rescore_actions: bool = False  # score the collected actions as the loss does before updating.
    # The collector's TanhNormal scores the exact pre-tanh sample, the loss the one rebuilt from the
    # rounded action; once tanh saturates these differ (a KL of ~0.01 with no update). Rescoring
    # makes them agree, but then the saturated samples with negative advantages push the pre-tanh
    # means further out in every update: it trained worse from scratch (run 30, docs/training.md)
    lr_min: float = 1e-6
    lr_max: float = 1e-2
    epochs: int = 5  # passes over each batch
    minibatch_size: int = 16384
    clip: float = 0.2  # PPO ratio clip
    critic_coef: float = 2.0
    reward_scale: float = 1.0  # the env's rewards x this before GAE and the critic (a TorchRL
    # RewardScaling transform; progress.csv still logs the unscaled returns)
    entropy_coef: float = 0.0
    gamma: float = 0.995
    lmbda: float = 0.95
    max_grad_norm: float = 1.0
    normalize_advantage: bool = True
    seed: int = 0
    device: str = "cpu"  # torch device for the networks (cuda when present and asked)
    matmul_dtype: str = "float32"  # float32 | bfloat16: the networks' inner layers in bfloat16
    # (autocast; first and last layers stay float32): a 1.4x faster PPO update on this machine
    # kind's AMX CPU (scripts/bench_update.py); saved with the run, so evaluation uses the same numerics
    checkpoint_every: int = 1  # iterations between checkpoints
    snapshot_every: int = 0  # also keep a copy of the checkpoint every this many iterations as
    # <run_dir>/snapshots/iter_NNNN.pt (to evaluate or study the policy as it was then); 0: off
    eval_every: int = 0  # iterations between deterministic evaluations on a fixed set of
    # configurations (and one after the last iteration); best.pt is then the best evaluated policy,
    # otherwise the best single-batch training success. 0: off. Counts as training time.
    eval_configs: int = 1024  # size of that set (sampled once, kept in <run_dir>/eval_configs.csv)
    eval_seed: int = 1_000_000  # its sampling seed (apart from the training seeds)
    eval_timestep: float | None = None  # physics step for those evaluations; None: env.sim.timestep
    curriculum: str | None = None  # env YAML of an easy start distribution (e.g. configs/easy.yaml):
    # the sampling ranges widen from it to the env's own (np_throw.curriculum); None: no curriculum
    curriculum_threshold: float = 0.8  # widen after an iteration with at least this training success
    curriculum_step: float = 0.1  # fraction of the way to the full ranges per widening
    reward_schedule: list[RewardStage] = field(default_factory=list)  # reward weights by trained
    # frames (e.g. the live term off once the policy throws); [] keeps env.reward throughout

    def validate(self) -> TrainConfig:
        """Raise ConfigError naming the first bad field; return self."""
        for name in ("num_envs", "horizon", "total_frames", "epochs", "minibatch_size", "checkpoint_every"):
            _check(int(getattr(self, name)) >= 1, f"train.{name}", f"must be >= 1, got {getattr(self, name)}")
        for name in ("lr", "kl_target", "clip", "lr_min", "lr_max", "reward_scale"):
            _check(getattr(self, name) > 0, f"train.{name}", f"must be > 0, got {getattr(self, name)}")
        for name in ("eval_every", "snapshot_every"):
            _check(getattr(self, name) >= 0, f"train.{name}", f"must be >= 0 (0: off), got {getattr(self, name)}")
        _check(self.eval_configs >= 1, "train.eval_configs", f"must be >= 1, got {self.eval_configs}")
        _check(self.eval_timestep is None or self.eval_timestep > 0, "train.eval_timestep",
               f"must be > 0 or null, got {self.eval_timestep}")
        _check(self.max_wall_time_s is None or self.max_wall_time_s > 0, "train.max_wall_time_s",
               f"must be > 0 or null, got {self.max_wall_time_s}")
        _check(0 < self.gamma <= 1 and 0 < self.lmbda <= 1, "train.gamma", "gamma and lmbda must be in (0, 1]")
        _check(self.lr_schedule in ("adaptive", "fixed"), "train.lr_schedule",
               f"must be adaptive or fixed, got {self.lr_schedule!r}")
        _check(all(int(h) >= 1 for h in self.actor_hidden + self.critic_hidden), "train.actor_hidden",
               "layer widths must be >= 1")
        _check(0 < self.curriculum_step <= 1, "train.curriculum_step", f"must be in (0, 1], got {self.curriculum_step}")
        _check(self.matmul_dtype in ("float32", "bfloat16"), "train.matmul_dtype",
               f"must be float32 or bfloat16, got {self.matmul_dtype!r}")
        _check(self.device == "cpu" or self.device.startswith("cuda"), "train.device",
               f"must be cpu or cuda[:i], got {self.device!r}")
        for i, stage in enumerate(self.reward_schedule):
            stage.validate(f"train.reward_schedule[{i}]")
        frames = [int(s.frames) for s in self.reward_schedule]
        _check(frames == sorted(frames), "train.reward_schedule", f"stages must be in frame order, got {frames}")
        return self


# ---------------------------------------------------------------- system identification


@dataclass
class ExciteConfig:
    """Minimum-jerk cyclic excitation trajectories (``python -m np_throw.sysid excite``)."""

    num_trajectories: int = 13
    duration: float = 3.2  # s per trajectory
    rate: float = 500.0  # Hz, the command stream sent to the robot
    amplitude: list[float] = _range(0.1, 0.7)  # rad, swing of one segment away from the centre
    segment_time: list[float] = _range(0.15, 1.0)  # s, one rest-to-rest segment (half a cycle)
    centre_spread: float = 0.25  # rad, each joint's centre = home + U(-spread, spread)
    limit_fraction: float = 0.9  # segments are slowed to stay within this fraction of the
    # robot's velocity / acceleration limits and of jerk_limit
    jerk_limit: float = 1000.0  # rad/s^3; higher than the policy's 150 so identification also
    # covers the accelerations of a throw
    seed: int = 0


@dataclass
class SyntheticConfig:
    """How ``excite --simulate`` turns command streams into "measured" hardware-layout logs."""

    log_rate: float = 20.0  # Hz
    jitter: float = 0.003  # s, uniform timestamp jitter
    noise_q: float = 5e-5  # rad, Gaussian position noise
    noise_qd: float = 1e-3  # rad/s, Gaussian velocity noise
    seed: int = 0


@dataclass
class SysidConfig:
    """Identification and diagnosis settings (``python -m np_throw.sysid``)."""

    pos_scale: float = 1e-3  # rad; residuals are (sim - measured) / scale, position and velocity
    vel_scale: float = 1e-2  # rad/s
    holdout: float = 0.3  # fraction of trajectories held out for scoring (at least one)
    min_improvement: float = 0.1  # a candidate must shrink the held-out gap by this fraction
    bic_threshold: float = 10.0  # ... and lower the BIC of the training fit by this much
    max_rounds: int = 3  # effects stack: each round runs on the model augmented so far
    scan_points: int = 9  # coarse scan of each candidate before the least-squares refinement
    throw_scan_points: int = 33  # the same for diagnose-throws (crossing points respond to the
    # object parameters unevenly: tumbling, slip onset), a denser scan finds the right basin
    max_iter: int = 25  # least-squares iterations
    window: float = 0.4  # s, time windows of the "where" report
    gain_samples: int = 128  # fit: random (stiffness, damping) sets tried in parallel
    gain_factor: float = 3.0  # fit: search stiffness and damping within [1/f, f] x the start
    seed: int = 0
    excite: ExciteConfig = field(default_factory=ExciteConfig)
    synthetic: SyntheticConfig = field(default_factory=SyntheticConfig)

    def validate(self) -> SysidConfig:
        """Raise ConfigError naming the first bad field; return self."""
        for name in ("pos_scale", "vel_scale", "window", "gain_factor"):
            _check(getattr(self, name) > 0, f"sysid.{name}", f"must be > 0, got {getattr(self, name)}")
        _check(0 < self.holdout < 1, "sysid.holdout", f"must be in (0, 1), got {self.holdout}")
        _check(self.gain_factor > 1, "sysid.gain_factor", f"must be > 1, got {self.gain_factor}")
        for name in ("max_rounds", "scan_points", "throw_scan_points", "max_iter", "gain_samples"):
            _check(int(getattr(self, name)) >= 1, f"sysid.{name}", "must be >= 1")
        e = self.excite
        _check(e.num_trajectories >= 1 and e.duration > 0 and e.rate > 0, "sysid.excite",
               "num_trajectories, duration and rate must be positive")
        _check_range(e, "sysid.excite", "amplitude", lo=0.0)
        _check_range(e, "sysid.excite", "segment_time", lo=1e-3)
        _check(0 < e.limit_fraction <= 1, "sysid.excite.limit_fraction", "must be in (0, 1]")
        y = self.synthetic
        _check(y.log_rate > 0 and y.jitter >= 0 and y.noise_q >= 0 and y.noise_qd >= 0, "sysid.synthetic",
               "log_rate must be > 0; jitter and noise >= 0")
        _check(y.jitter < 0.5 / y.log_rate, "sysid.synthetic.jitter", "must be below half the log period")
        return self


@dataclass
class Config:
    """A whole run: the environment, the trainer and system identification."""

    env: EnvConfig = field(default_factory=EnvConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    sysid: SysidConfig = field(default_factory=SysidConfig)

    def validate(self) -> Config:
        """Validate all sections."""
        self.env.validate()
        self.train.validate()
        self.sysid.validate()
        return self


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> Config:
    """A run config from a YAML file with ``env:`` and ``train:`` sections (None: paper.yaml);
    overrides are ``section.key=value`` strings, e.g. ``train.lr=3e-4``."""
    data = read_yaml(CONFIG_DIR / "paper.yaml" if path is None else path)
    data = apply_overrides(dict(data), list(overrides or []))
    return from_dict(Config, data).validate()


# ---------------------------------------------------------------- planning, safety, deployment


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
    tolerance: float = 1e-6  # relative slack on the joint limits (the integrator clips at them)
    end_speed: float = 0.01  # rad/s; the stream must end slower than this on every joint (at rest)

    def validate(self) -> SafetyConfig:
        """Raise ConfigError naming the first bad field; return self."""
        _check(len(self.q_limit) == 6 and all(v > 0 for v in self.q_limit), "plan.safety.q_limit",
               f"needs 6 positive values (UR joints), got {self.q_limit}")
        for name in ("qd_limit", "qdd_limit", "ee_speed_limit"):
            _check(getattr(self, name) > 0, f"plan.safety.{name}", f"must be > 0, got {getattr(self, name)}")
        _check(self.tolerance >= 0, "plan.safety.tolerance", f"must be >= 0, got {self.tolerance}")
        _check(self.end_speed > 0, "plan.safety.end_speed", f"must be > 0, got {self.end_speed}")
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
    # wrist_3 are held at ur_held. The defaults put a real UR5e's wrist where the planar model has it
    # (wrist_2 on the tray-normal side of wrist_1): see docs/planning.md.
    ur_offset: list[float] = field(default_factory=lambda: [0.0, 0.0, math.pi])  # rad
    ur_held: list[float] = field(default_factory=lambda: [0.0, -math.pi / 2, math.pi])  # rad
    clearance_pairs: list[str] = field(default_factory=lambda: [
        "tray", "object", "upper_arm_geom", "forearm_geom", "wrist_1_geom", "wrist_2_geom"])  # geoms
    # checked against the stand and the floor (the object against the floor only until release)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def validate(self) -> PlanConfig:
        """Raise ConfigError naming the first bad field; return self."""
        _check(self.candidates >= 1, "plan.candidates", f"must be >= 1, got {self.candidates}")
        _check(self.rate > 0, "plan.rate", f"must be > 0, got {self.rate}")
        _check(self.sim_timestep is None or self.sim_timestep > 0, "plan.sim_timestep",
               f"must be > 0 or null, got {self.sim_timestep}")
        for name in ("brake_omega", "brake_time", "rest_speed", "motion_threshold"):
            _check(getattr(self, name) > 0, f"plan.{name}", f"must be > 0, got {getattr(self, name)}")
        _check(len(self.ur_offset) == 3, "plan.ur_offset", f"needs 3 values, got {self.ur_offset}")
        _check(len(self.ur_held) == 3, "plan.ur_held", f"needs 3 values, got {self.ur_held}")
        self.safety.validate()
        return self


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
        for name in ("rate", "speedj_acceleration", "start_speed", "start_acceleration", "start_tolerance",
                     "stop_deceleration", "max_tracking_error", "max_late", "derived_accel_slack"):
            _check(getattr(self, name) > 0, f"deploy.{name}", f"must be > 0, got {getattr(self, name)}")
        return self


def load_section(cls: type, section: str, path: str | Path | None = None,
                 overrides: list[str] | None = None) -> Any:
    """Config dataclass ``cls`` from the ``section:`` of a YAML file (None: defaults), with
    ``section.key=value`` overrides (e.g. ``plan.safety.ee_speed_limit=4.5``)."""
    data = {} if path is None else dict(read_yaml(path).get(section) or {})
    items = []
    for item in overrides or []:
        key = item.split("=", 1)[0].strip()
        if not key.startswith(section + "."):
            raise ConfigError(f"override {item!r}: expected {section}.key=value")
        items.append(item[len(section) + 1:])
    return from_dict(cls, apply_overrides(data, items), f"{section}.").validate()
