"""The library of candidate model effects that system identification can name and add.

An effect is a small, named change to the robot model with its own parameters. There are
three kinds (``Effect.kind``; ``np_throw.sysid.throws`` adds a fourth, ``object``, for the
thrown object's parameters):

- command effects change the reference the joint servos track (delay, lag, rate limits),
  as a stateful filter over chunks of the physics-rate command stream, so the same code
  runs over a whole logged trajectory and, step by step, inside the training env;
- model effects change MuJoCo parameters of the arm (gains, joint friction, payload);
- state effects depend on the simulated arm's own state: before every chunk of physics
  steps (``sim.switch_period``, 10 ms) they set the servos' torque limits from the joint
  speeds (a motor's torque falls with speed), in identification as in the training env.

Parameters are batched: ``p`` has one row per simulation, ``[S, k]``, so many parameter
values are simulated side by side in one ``mujoco.batch`` rollout. Per-joint parameters
expand to one column per planar joint. Adding an effect is one subclass registered with
``@register``; nothing else changes. ``EFFECTS`` maps names to classes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np


@dataclass(frozen=True)
class Param:
    """One parameter of an effect: bounds, the value that means "no effect", the unit."""

    name: str
    lower: float
    upper: float
    null: float  # the value at which the effect vanishes
    unit: str
    per_joint: bool = False  # one value per planar joint


@dataclass
class ModelParams:
    """Per-simulation arm parameters that model effects edit in place, each [S, J] (payload [S])."""

    kp: np.ndarray  # N m / rad, servo stiffness
    kd: np.ndarray  # N m s / rad, servo damping
    frictionloss: np.ndarray  # N m, Coulomb joint friction
    damping: np.ndarray  # N m s / rad, viscous joint friction
    payload: np.ndarray  # kg added to the tray

    @classmethod
    def nominal(cls, kp: np.ndarray, kd: np.ndarray, num_sims: int) -> ModelParams:
        """The identified baseline for ``num_sims`` simulations."""
        kp = np.broadcast_to(np.asarray(kp, dtype=np.float64), (num_sims, len(kp))).copy()
        kd = np.broadcast_to(np.asarray(kd, dtype=np.float64), (num_sims, len(kd))).copy()
        return cls(kp=kp, kd=kd, frictionloss=np.zeros_like(kp), damping=np.zeros_like(kp),
                   payload=np.zeros(num_sims))


    def write(self, views: dict[str, np.ndarray], dof: np.ndarray, tray: int, tray_mass: float,
              tray_inertia: np.ndarray) -> None:
        """Write into a ``mujoco.batch`` model's per-sim arrays (``Batch.expand`` views keyed by
        field: actuator_biasprm, dof_frictionloss, dof_damping, body_mass, body_inertia) at the
        arm's dofs ``dof``; the payload adds to the tray body (inertia scaled with the mass).
        Call ``Batch.set_const`` afterwards."""
        views["actuator_biasprm"][:, :, 1] = -self.kp
        views["actuator_biasprm"][:, :, 2] = -self.kd
        views["dof_frictionloss"][:, dof] = self.frictionloss
        views["dof_damping"][:, dof] = self.damping
        m = np.maximum(tray_mass + self.payload, 1e-3)
        views["body_mass"][:, tray] = m
        views["body_inertia"][:, tray] = np.asarray(tray_inertia) * (m / tray_mass)[:, None]


ARM_FIELDS = ("actuator_biasprm", "dof_frictionloss", "dof_damping", "body_mass", "body_inertia")  # ModelParams.write


class Effect:
    """Base class: a named model change with parameters ``params``."""

    name: ClassVar[str]
    kind: ClassVar[str]  # "command", "model" or "state" ("object": np_throw.sysid.throws)
    summary: ClassVar[str]
    params: ClassVar[tuple[Param, ...]]

    @classmethod
    def size(cls, n_joints: int) -> int:
        """Number of scalar parameters (per-joint ones count once per joint)."""
        return sum(n_joints if p.per_joint else 1 for p in cls.params)

    @classmethod
    def labels(cls, joint_names: list[str] | tuple[str, ...]) -> list[str]:
        """Names of the scalar parameters, e.g. ``coulomb[elbow]``."""
        out = []
        for p in cls.params:
            out += [f"{p.name}[{j}]" for j in joint_names] if p.per_joint else [p.name]
        return out

    @classmethod
    def bounds(cls, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the scalar parameters."""
        lo, hi = [], []
        for p in cls.params:
            m = n_joints if p.per_joint else 1
            lo += [p.lower] * m
            hi += [p.upper] * m
        return np.array(lo), np.array(hi)

    @classmethod
    def null(cls, n_joints: int) -> np.ndarray:
        """The parameter vector at which the effect vanishes."""
        return np.concatenate([[p.null] * (n_joints if p.per_joint else 1) for p in cls.params]).astype(float)

    @classmethod
    def to_dict(cls, p: np.ndarray, n_joints: int) -> dict[str, float | list[float]]:
        """Parameter vector -> {name: value or per-joint list} (the YAML form)."""
        out: dict[str, float | list[float]] = {}
        i = 0
        for prm in cls.params:
            if prm.per_joint:
                out[prm.name] = [float(v) for v in p[i:i + n_joints]]
                i += n_joints
            else:
                out[prm.name] = float(p[i])
                i += 1
        return out

    @classmethod
    def from_dict(cls, values: dict, n_joints: int) -> np.ndarray:
        """The YAML form -> parameter vector, checking names and bounds."""
        unknown = set(values) - {p.name for p in cls.params}
        if unknown:
            raise ValueError(f"effect {cls.name!r}: unknown parameter(s) {sorted(unknown)}; "
                             f"expected {[p.name for p in cls.params]}")
        out = []
        for prm in cls.params:
            v = values.get(prm.name, prm.null)
            vals = [float(x) for x in (v if isinstance(v, (list, tuple)) else [v] * (n_joints if prm.per_joint else 1))]
            if len(vals) != (n_joints if prm.per_joint else 1):
                raise ValueError(f"effect {cls.name!r}: {prm.name} needs {n_joints if prm.per_joint else 1} value(s)")
            for x in vals:
                if not (min(prm.lower, prm.null) <= x <= max(prm.upper, prm.null)):
                    raise ValueError(f"effect {cls.name!r}: {prm.name}={x} outside "
                                     f"[{prm.lower}, {prm.upper}] {prm.unit}")
            out += vals
        return np.array(out, dtype=float)

    # command effects -------------------------------------------------------
    def init_state(self, q0: np.ndarray, qd0: np.ndarray, p: np.ndarray, dt: float) -> dict:
        """Filter state for simulations starting at reference q0, qd0 [S, J]."""
        return {}

    def filter(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray, state: dict,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference chunk [S, T, J] -> the reference the servos actually track."""
        return q, qd

    # model effects ---------------------------------------------------------
    def apply(self, m: ModelParams, p: np.ndarray) -> None:
        """Edit the per-simulation arm parameters in place."""

    # state effects ---------------------------------------------------------
    def torque_limits(self, qd: np.ndarray, p: np.ndarray, limit: np.ndarray) -> np.ndarray:
        """The servos' torque limits [S, J] at joint speeds qd [S, J] (nominal ``limit`` [J])."""
        return np.broadcast_to(limit, qd.shape).copy()


EFFECTS: dict[str, type[Effect]] = {}


def register(cls: type[Effect]) -> type[Effect]:
    """Class decorator adding an effect to ``EFFECTS``."""
    EFFECTS[cls.name] = cls
    return cls


def get_effect(name: str) -> type[Effect]:
    """The effect class called ``name`` (a clear error listing the library otherwise)."""
    if name not in EFFECTS:
        raise ValueError(f"unknown effect {name!r}; the library has {sorted(EFFECTS)}")
    return EFFECTS[name]


@register
class CommandDelay(Effect):
    """The servos track the command ``delay`` seconds late (communication and control latency)."""

    name = "delay"
    kind = "command"
    summary = "transport delay between command and servo"
    params = (Param("delay", 0.0, 0.1, 0.0, "s"),)

    def init_state(self, q0: np.ndarray, qd0: np.ndarray, p: np.ndarray, dt: float) -> dict:
        n = int(np.ceil(self.params[0].upper / dt)) + 2
        return {"q": np.repeat(q0[:, None], n, 1), "qd": np.repeat(qd0[:, None], n, 1)}

    def filter(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray, state: dict,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
        hist = state["q"].shape[1]
        t = q.shape[1]
        bq = np.concatenate([state["q"], q], 1)
        bqd = np.concatenate([state["qd"], qd], 1)
        shift = np.clip(p[:, 0] / dt, 0.0, hist - 1)  # [S] samples back
        pos = hist + np.arange(t)[None, :] - shift[:, None]  # [S, T] fractional index
        i0 = np.floor(pos).astype(int)
        f = (pos - i0)[..., None]
        rows = np.arange(q.shape[0])[:, None]
        i1 = np.minimum(i0 + 1, bq.shape[1] - 1)
        out_q = bq[rows, i0] * (1 - f) + bq[rows, i1] * f
        out_qd = bqd[rows, i0] * (1 - f) + bqd[rows, i1] * f
        state["q"], state["qd"] = bq[:, -hist:], bqd[:, -hist:]
        return out_q, out_qd


@register
class TrackingLag(Effect):
    """The servo reference is a first-order low-pass of the command (time constant ``tau``)."""

    name = "lag"
    kind = "command"
    summary = "first-order tracking lag of the reference"
    params = (Param("tau", 0.0, 0.2, 0.0, "s"),)

    def init_state(self, q0: np.ndarray, qd0: np.ndarray, p: np.ndarray, dt: float) -> dict:
        return {"q": q0.copy(), "qd": qd0.copy()}

    def filter(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray, state: dict,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
        alpha = (1.0 - np.exp(-dt / np.maximum(p[:, 0], 1e-9)))[:, None]  # [S, 1]
        j = q.shape[2]
        x = np.ascontiguousarray(np.concatenate([q, qd], 2).transpose(1, 0, 2))  # [T, S, 2J], time-major
        y = np.concatenate([state["q"], state["qd"]], 1)
        out, d = np.empty_like(x), np.empty_like(y)
        for k in range(len(x)):
            np.subtract(x[k], y, out=d)
            d *= alpha
            y += d
            out[k] = y
        state["q"], state["qd"] = y[:, :j], y[:, j:]
        out = out.transpose(1, 0, 2)
        return out[..., :j], out[..., j:]


@register
class VelocitySaturation(Effect):
    """The reference velocity saturates at ``qd_max``; the position reference loses what the
    clipped velocity misses and does not catch up (as under ``speedJ`` velocity control)."""

    name = "velocity_limit"
    kind = "command"
    summary = "joint velocity saturation"
    params = (Param("qd_max", 0.3, 6.0, 6.0, "rad/s"),)

    def init_state(self, q0: np.ndarray, qd0: np.ndarray, p: np.ndarray, dt: float) -> dict:
        return {"dq": np.zeros_like(q0)}

    def filter(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray, state: dict,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
        v = p[:, :1, None]  # [S, 1, 1]
        out_qd = np.clip(qd, -v, v)
        dq = state["dq"][:, None] + np.cumsum(out_qd - qd, axis=1) * dt
        state["dq"] = dq[:, -1]
        return q + dq, out_qd


@register
class AccelerationSaturation(Effect):
    """The reference velocity changes at most at ``qdd_max``; the position reference loses
    what the velocity deficit integrates to."""

    name = "acceleration_limit"
    kind = "command"
    summary = "joint acceleration saturation"
    params = (Param("qdd_max", 2.0, 80.0, 80.0, "rad/s^2"),)

    def init_state(self, q0: np.ndarray, qd0: np.ndarray, p: np.ndarray, dt: float) -> dict:
        return {"qd": qd0.copy(), "dq": np.zeros_like(q0)}

    def filter(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray, state: dict,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
        step = p[:, :1] * dt
        yd = state["qd"]
        out_qd = np.empty_like(qd)
        for k in range(q.shape[1]):
            yd = yd + np.clip(qd[:, k] - yd, -step, step)
            out_qd[:, k] = yd
        dq = state["dq"][:, None] + np.cumsum(out_qd - qd, axis=1) * dt
        state["qd"], state["dq"] = yd, dq[:, -1]
        return q + dq, out_qd


@register
class VelocityTracking(Effect):
    """How a UR controller follows a streamed velocity command (``speedJ``): it keeps a velocity
    reference of its own that moves toward the command plus ``k_pos`` times the position it has
    fallen behind, changes at most ``qdd_max`` on the joint that changes most (the others scaled
    along, as URScript's ``speedj`` acceleration is the leading axis's), and never exceeds
    ``qd_max``. Where the command asks for more than that, the arm falls behind, overshoots the
    command to catch up, and the last of the deficit fades at the rate ``k_pos``. The servos
    track the integral of that reference."""

    name = "velocity_tracking"
    kind = "command"
    summary = "speedJ velocity tracking: leading-axis acceleration limit, speed cap, position catch-up"
    params = (Param("qdd_max", 2.0, 80.0, 80.0, "rad/s^2"),
              Param("k_pos", 0.0, 20.0, 0.0, "1/s"),
              Param("qd_max", 0.3, 6.0, 6.0, "rad/s"))

    def init_state(self, q0: np.ndarray, qd0: np.ndarray, p: np.ndarray, dt: float) -> dict:
        return {"qd": qd0.copy(), "dq": np.zeros_like(q0)}

    def filter(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray, state: dict,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
        step, k, vmax = p[:, :1] * dt, p[:, 1:2], p[:, 2:3]  # [S, 1]
        yd, dq = state["qd"], state["dq"]  # the controller's velocity; its position - the command's
        out_qd, out_dq = np.empty_like(qd), np.empty_like(q)
        for i in range(q.shape[1]):
            change = np.clip(qd[:, i] - k * dq, -vmax, vmax) - yd
            lead = np.abs(change).max(axis=1, keepdims=True)
            yd = yd + change * np.minimum(1.0, step / np.maximum(lead, 1e-12))
            dq = dq + (yd - qd[:, i]) * dt
            out_qd[:, i], out_dq[:, i] = yd, dq
        state["qd"], state["dq"] = yd, dq
        return q + out_dq, out_qd


@register
class CoulombFriction(Effect):
    """Dry joint friction of ``coulomb`` N m per joint (MuJoCo ``dof_frictionloss``)."""

    name = "coulomb_friction"
    kind = "model"
    summary = "Coulomb (dry) joint friction"
    params = (Param("coulomb", 0.0, 40.0, 0.0, "N m", per_joint=True),)

    def apply(self, m: ModelParams, p: np.ndarray) -> None:
        m.frictionloss += p


@register
class ViscousFriction(Effect):
    """Viscous joint friction of ``viscous`` N m s/rad per joint (MuJoCo ``dof_damping``)."""

    name = "viscous_friction"
    kind = "model"
    summary = "viscous joint friction"
    params = (Param("viscous", 0.0, 200.0, 0.0, "N m s/rad", per_joint=True),)

    def apply(self, m: ModelParams, p: np.ndarray) -> None:
        m.damping += p


@register
class GainMismatch(Effect):
    """The servo's stiffness and damping are ``gain`` times the identified ones, per joint."""

    name = "gain_mismatch"
    kind = "model"
    summary = "servo gain mismatch (stiffness and damping scaled)"
    params = (Param("gain", 0.2, 5.0, 1.0, "x", per_joint=True),)

    def apply(self, m: ModelParams, p: np.ndarray) -> None:
        m.kp *= p
        m.kd *= p


@register
class TorqueSpeedLimit(Effect):
    """The servos' torque limit falls with joint speed, as a motor's does under its back-EMF:
    at speed |qd| a joint can give ``torque_limit x (1 - drop x |qd| / 3 rad/s)`` (at least 5 %),
    ``drop`` the fraction lost at the UR5e's 3 rad/s. Set from the simulated speed every 10 ms."""

    name = "torque_speed_limit"
    kind = "state"
    summary = "torque limit falling with joint speed"
    params = (Param("drop", 0.0, 0.95, 0.0, "fraction at 3 rad/s"),)
    REF_SPEED: ClassVar[float] = 3.0  # rad/s

    def torque_limits(self, qd: np.ndarray, p: np.ndarray, limit: np.ndarray) -> np.ndarray:
        return limit[None] * np.clip(1.0 - p[:, :1] * np.abs(qd) / self.REF_SPEED, 0.05, 1.0)


@register
class PayloadMass(Effect):
    """``payload`` kg more (or less) on the tray than the model has."""

    name = "payload_mass"
    kind = "model"
    summary = "payload mass error at the tray"
    params = (Param("payload", -0.35, 3.0, 0.0, "kg"),)

    def apply(self, m: ModelParams, p: np.ndarray) -> None:
        m.payload += p[:, 0]


def parse_effects(entries: list[dict], n_joints: int) -> list[tuple[Effect, np.ndarray]]:
    """``robot.effects`` entries ``{name, params}`` -> (effect, parameter vector) pairs."""
    out = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or set(entry) - {"name", "params"} or "name" not in entry:
            raise ValueError(f"entry {i} must be a mapping with 'name' and 'params', got {entry!r}")
        cls = get_effect(str(entry["name"]))
        out.append((cls(), cls.from_dict(dict(entry.get("params") or {}), n_joints)))
    return out


def effects_to_config(effects: list[tuple[Effect, np.ndarray]], n_joints: int) -> list[dict]:
    """(effect, parameters) pairs -> ``robot.effects`` entries for a YAML model file."""
    return [{"name": eff.name, "params": eff.to_dict(np.asarray(p).reshape(-1), n_joints)} for eff, p in effects]


@register
class ServoGains(Effect):
    """Stiffness and damping scaled separately per joint. The free parameters of the paper's
    actuator identification (``sysid fit``), and a diagnosis candidate: a controller that
    tracks a streamed velocity command (``speedJ``) and corrects position errors only weakly
    shows as a low stiffness beside the damping, position errors that build up in fast
    motion and fade slowly."""

    name = "servo_gains"
    kind = "model"
    summary = "PD actuator stiffness and damping"
    params = (Param("stiffness_scale", 0.005, 20.0, 1.0, "x", per_joint=True),
              Param("damping_scale", 0.05, 20.0, 1.0, "x", per_joint=True))

    def apply(self, m: ModelParams, p: np.ndarray) -> None:
        m.kp *= p[:, :3]
        m.kd *= p[:, 3:6]
