"""Batched physics: the throwing model with per-sim objects, behind one interface (``SimBase``)
with two implementations chosen by ``env.sim.backend``: ``BatchSim`` (``mujoco.batch`` on CPU
threads, the default) and ``np_throw.envs.warp_physics.WarpSim`` (MuJoCo Warp on
``env.sim.device``). ``make_sim`` builds the configured one.

Static and dynamic friction: MuJoCo has one coefficient per contact, so every
``sim.switch_period`` (10 ms) each simulation's object friction is set to ``mu_s`` while the
object sticks to the tray (tangential contact speed below ``sim.slip_speed``) and to
``mu_k`` while it slides. Contacts take the object's coefficient (its geom has the higher priority).

Torque limits: the PD law is integrated implicitly (its damping term, by ``implicitfast``)
and clamped to the UR5e limits by ``forcerange``; MuJoCo drops the damping derivative of a
clamped actuator, so saturated joints are not over-damped (checked in the tests).

"On the tray" (the complement of the paper's thrown flag): a tray-object contact exists, or
the object's lowest point is within ``sim.contact_gap`` above the tray surface while over
it. Soft contacts flicker on and off at sub-millimetre separations; without the gap each
flicker would count as a release.
"""

from __future__ import annotations

import functools
import operator
from dataclasses import dataclass, fields

import mujoco
import mujoco.batch
import numpy as np
import torch

from np_throw.envs.actuator_net import LearnedActuator
from np_throw.envs.config import PLANAR_JOINTS, EnvConfig
from np_throw.envs.effects import ARM_FIELDS, Effect, ModelParams, parse_effects
from np_throw.envs.model import (
    ARM_GEOMS,
    ModelIndex,
    build_model,
    object_aabb,
    object_geom_size,
    object_inertia,
)

MAX_PENETRATION = 0.02  # m
CTRL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL)
RECORD = ("qpos", "qvel", "sensordata")


@dataclass
class SubstepRecord:
    """What each substep leaves for the task functions; arrays are [N, n_sub, ...]."""

    obj_pos: np.ndarray  # world x, z, pitch of the object
    obj_vel: np.ndarray  # world vx, vz, pitch rate
    tray_contact: np.ndarray  # bool, object touches the tray
    floor_contact: np.ndarray  # bool, object touches the floor
    stand_contact: np.ndarray  # bool, object touches the stand
    robot_env_contact: np.ndarray  # bool, arm or tray touches floor or stand
    arm_contact: np.ndarray  # bool, object touches the robot other than the tray
    ee_speed: np.ndarray  # m/s, tray-site linear speed
    slipping: np.ndarray  # bool, kinetic friction in use

    def to_host(self) -> SubstepRecord:
        """This record of torch tensors as numpy arrays (floats in float64)."""
        out = {}
        for f in fields(self):
            x = getattr(self, f.name).cpu()
            out[f.name] = x.numpy() if x.dtype == torch.bool else x.double().numpy()
        return SubstepRecord(**out)


def apply_state_effects(effects: list[tuple[Effect, np.ndarray]], forcerange: np.ndarray, qd: np.ndarray,
                        limit: np.ndarray) -> None:
    """Set the per-sim actuator torque limits (a ``Batch.expand`` view [S, J, 2]) from the
    state effects at joint speeds qd [S, J]; several effects give the smallest limit."""
    hi = np.broadcast_to(limit, qd.shape).copy()
    for eff, p in effects:
        hi = np.minimum(hi, eff.torque_limits(qd, p, limit))
    forcerange[:, :, 0], forcerange[:, :, 1] = -hi, hi


class SimBase:
    """What every physics backend shares: the model, its index, the per-sim object and
    correction arrays (numpy, on the host), the effects of ``robot.effects`` and the on-tray
    test. A backend provides ``qpos``/``qvel`` (numpy [N, nq] / [N, nv]), ``sensor``,
    ``set_objects``, ``reset``, ``on_tray`` and ``step``, and writes the model effects' arrays
    in ``_write_model_params``."""

    def __init__(self, cfg: EnvConfig, num_envs: int):
        self.cfg = cfg
        self.num_envs = n = int(num_envs)
        self.model = build_model(cfg)
        self.idx = ModelIndex.of(self.model)
        self.mu_s = np.full(n, float(np.mean(cfg.object.mu_s)))
        self.mu_k = np.full(n, float(np.mean(cfg.object.mu_k)))
        o = cfg.object  # model corrections, per simulation (sysid sets them per parameter set)
        self.mu_s_scale = np.full(n, o.mu_s_scale)
        self.mu_k_scale = np.full(n, o.mu_k_scale)
        self.restitution = np.full(n, o.restitution)
        self.drag = np.full(n, o.drag)
        self.half_height = np.full(n, float(np.mean(cfg.object.height)) / 2)
        self.half_width = np.full(n, float(np.mean(cfg.object.width)) / 2)
        self._torque_limit = np.array(self.model.actuator_forcerange[:, 1])

    def _apply_effects(self, cfg: EnvConfig, n: int) -> None:
        """Per-sim gains, joint friction and payload, and the command filters, of ``robot.effects``
        and ``robot.actuator_model`` (identified by ``np_throw.sysid``; none by default)."""
        params = ModelParams.nominal(cfg.robot.stiffness, cfg.robot.damping, n)
        self._command_effects: list[tuple[Effect, np.ndarray, dict]] = []
        self._state_effects: list[tuple[Effect, np.ndarray]] = []
        model_effects = False
        effects = parse_effects(cfg.robot.effects, len(PLANAR_JOINTS))
        if cfg.robot.actuator_model:  # a learned actuator model: the last command filter
            effects.append((LearnedActuator.load(cfg.robot.actuator_model), np.zeros(0)))
        for eff, p in effects:
            p = np.tile(p, (n, 1))
            if eff.kind == "command":
                q0 = np.tile(np.asarray(cfg.robot.home, dtype=np.float64), (n, 1))
                self._command_effects.append((eff, p, eff.init_state(q0, np.zeros_like(q0), p, cfg.sim.timestep)))
            elif eff.kind == "state":
                self._state_effects.append((eff, p))
            else:
                eff.apply(params, p)
                model_effects = True
        self.kp, self.kd = params.kp, params.kd
        if model_effects:
            self._write_model_params(params)

    def _write_model_params(self, params: ModelParams) -> None:
        raise NotImplementedError

    def _model_param_arrays(self, params: ModelParams) -> dict[str, np.ndarray]:
        """The per-sim model arrays [N, ...] of ``ARM_FIELDS`` with ``params`` written into them."""
        m, n = self.model, self.num_envs
        views = {name: np.repeat(np.array(getattr(m, name))[None], n, 0) for name in ARM_FIELDS}
        tray = int(m.body("tray").id)
        params.write(views, self.idx.arm_dof, tray, float(m.body_mass[tray]), m.body_inertia[tray])
        return views

    def _object_arrays(self, params: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The object's geom size, bounds and body inertia [n, ...] for ``set_objects`` params."""
        o = self.cfg.object
        w, h, m = params["width"], params["height"], params["mass"]
        d = w if o.depth is None else np.full_like(w, o.depth)
        aabb = object_aabb(o.shape, w, d, h)
        return {"geom_size": object_geom_size(o.shape, w, d, h), "geom_aabb": aabb,
                "geom_rbound": np.linalg.norm(aabb[:, 3:], axis=-1), "body_mass": m,
                "body_inertia": object_inertia(o.shape, m, w, d, h)}

    def _set_object_host(self, ids: np.ndarray, params: dict[str, np.ndarray]) -> None:
        """The host-side part of ``set_objects``: friction, half sizes."""
        self.mu_s[ids] = params["mu_s"] * self.mu_s_scale[ids]
        self.mu_k[ids] = params["mu_k"] * self.mu_k_scale[ids]
        self.half_height[ids] = params["height"] / 2
        self.half_width[ids] = params["width"] / 2

    def _placement(self, ids: np.ndarray, q0: np.ndarray, tray: np.ndarray) -> np.ndarray:
        """Object x, z, pitch [n, 3] centred on the tray at ``tray`` (world x, y, z [n, 3]) for joints q0."""
        pitch = q0.sum(axis=1)
        # centre half a height along the tray normal (sin, cos of the pitch in x, z)
        return np.stack([tray[:, 0] + self.half_height[ids] * np.sin(pitch),
                         tray[:, 2] + self.half_height[ids] * np.cos(pitch), pitch], axis=1)

    def _reset_command_effects(self, ids: np.ndarray, q0: np.ndarray) -> None:
        for eff, p, state in self._command_effects:
            fresh = eff.init_state(q0, np.zeros_like(q0), p[ids], self.cfg.sim.timestep)
            for key, value in fresh.items():
                state[key][ids] = value

    def _filtered(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The commands after the command effects' filters."""
        for eff, p, state in self._command_effects:
            q_ref, qd_ref = eff.filter(q_ref, qd_ref, p, state, self.cfg.sim.timestep)
        return q_ref, qd_ref

    def _controls(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> np.ndarray:
        """Controls [N, c, 3] for a chunk of substeps: ctrl = kp q_ref + kd qd_ref."""
        return self.kp[:, None] * q_ref + self.kd[:, None] * qd_ref

    def _chunk(self, n_sub: int) -> int:
        """Physics steps between friction switches: the largest divisor of n_sub that fits
        ``sim.switch_period``."""
        per = max(1, int(round(self.cfg.sim.switch_period / self.cfg.sim.timestep)))
        return max(d for d in range(1, min(per, n_sub) + 1) if n_sub % d == 0)

    def _damping_ratio(self, e: np.ndarray) -> np.ndarray:
        """Contact damping ratio giving restitution ``e`` (a damped spring bounces back with
        e = exp(-zeta pi / sqrt(1 - zeta^2))); e = 0 keeps ``sim.solref``."""
        e = np.asarray(e, dtype=np.float64)
        ln = np.log(np.clip(e, 1e-9, 1.0))
        return np.where(e > 0, -ln / np.sqrt(np.pi**2 + ln**2), self.cfg.sim.solref[1])

    def _record(self, qp, qv, sd, on):  # noqa: ANN001, ANN202
        """The substep record of states qp, qv, sensordata sd and on-tray flags on, [N, n_sub, ...]:
        numpy arrays, or torch tensors (a record of tensors, for a device backend to copy back)."""
        s = self.idx.sensors
        rel_vx = abs(sd[..., s["object_rel_linvel"].start])
        arm = [sd[..., s[f"arm_contact_{g}"].start] > 0 for g in ARM_GEOMS]
        return SubstepRecord(
            obj_pos=qp[..., self.idx.obj_qpos],
            obj_vel=qv[..., self.idx.obj_dof],
            tray_contact=on,
            floor_contact=sd[..., s["floor_contact"].start] > 0,
            stand_contact=sd[..., s["stand_contact"].start] > 0,
            robot_env_contact=(sd[..., s["robot_floor_contact"].start] > 0)
            | (sd[..., s["robot_stand_contact"].start] > 0),
            arm_contact=functools.reduce(operator.or_, arm),
            ee_speed=(sd[..., s["tray_linvel"]] ** 2).sum(-1) ** 0.5,
            slipping=on & (rel_vx > self.cfg.sim.slip_speed),
        )

    def _on_tray(self, sd, qpos, half_width=None, half_height=None):  # noqa: ANN001, ANN202
        """On-tray test for sensordata [N, ..., nsensordata] and qpos [N, ..., nq]: numpy arrays,
        or torch tensors with the half sizes given as tensors of the same device."""
        s = self.idx.sensors
        hw = self.half_width if half_width is None else half_width
        hh = self.half_height if half_height is None else half_height
        found = sd[..., s["tray_contact"].start] > 0
        rel = sd[..., s["object_rel_pos"]]
        phi = qpos[..., int(self.idx.obj_qpos[2])] - sum(qpos[..., int(a)] for a in self.idx.arm_qpos)
        extra = (slice(None),) + (None,) * (qpos.ndim - 2)
        hw, hh = hw[extra], hh[extra]
        sin, cos = (phi.sin(), phi.cos()) if hasattr(phi, "sin") else (np.sin(phi), np.cos(phi))
        low = hw * abs(sin) + hh * abs(cos)
        over = abs(rel[..., 0]) < self.cfg.tray.size[0] / 2 + hw
        gap = rel[..., 2] - low
        # below the tray plane by more than a soft-contact penetration is not "on" it
        return found | ((gap < self.cfg.sim.contact_gap) & (gap > -MAX_PENETRATION) & over)

    @property
    def arm_q(self) -> np.ndarray:
        """Measured planar joint positions [N, 3]."""
        return self.qpos[:, self.idx.arm_qpos]

    @property
    def arm_qd(self) -> np.ndarray:
        """Measured planar joint velocities [N, 3]."""
        return self.qvel[:, self.idx.arm_dof]

    @property
    def obj_pos(self) -> np.ndarray:
        """Object world x, z, pitch [N, 3]."""
        return self.qpos[:, self.idx.obj_qpos]

    @property
    def obj_vel(self) -> np.ndarray:
        """Object world vx, vz, pitch rate [N, 3]."""
        return self.qvel[:, self.idx.obj_dof]


class BatchSim(SimBase):
    """N simulations of the throwing model stepped by ``mujoco.batch`` on all cores."""

    def __init__(self, cfg: EnvConfig, num_envs: int):
        super().__init__(cfg, num_envs)
        self.batch = mujoco.batch.Batch(self.model, self.num_envs, cfg.sim.nthread, persistent=True)
        b = self.batch
        self._geom_size = b.expand("geom_size")
        self._geom_rbound = b.expand("geom_rbound")
        self._geom_aabb = b.expand("geom_aabb")
        self._geom_friction = b.expand("geom_friction")
        self._body_mass = b.expand("body_mass")
        self._body_inertia = b.expand("body_inertia")
        self.qpos = b.bind("qpos")
        self.qvel = b.bind("qvel")
        self.ctrl = b.bind("ctrl")
        self._apply_effects(cfg, self.num_envs)
        if self._state_effects:
            self._forcerange = b.expand("actuator_forcerange")
        self._geom_solref = b.expand("geom_solref")
        self._xfrc = b.bind("xfrc_applied")
        self._slipping = np.zeros(self.num_envs, dtype=bool)
        self._warn0 = np.array(b.warning, copy=True)

    def _write_model_params(self, params: ModelParams) -> None:
        b = self.batch
        views = {"actuator_biasprm": b.expand("actuator_biasprm"), "dof_frictionloss": b.expand("dof_frictionloss"),
                 "dof_damping": b.expand("dof_damping"), "body_mass": self._body_mass,
                 "body_inertia": self._body_inertia}  # the last two are also expanded for the object
        tray = int(self.model.body("tray").id)
        params.write(views, self.idx.arm_dof, tray, float(self.model.body_mass[tray]), self.model.body_inertia[tray])
        b.set_const(np.arange(self.num_envs))

    # ------------------------------------------------------------ state access

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite every simulation's joint positions [N, nq] and velocities [N, nv]."""
        self.qpos[:], self.qvel[:] = qpos, qvel
        self.batch.forward(np.arange(self.num_envs))

    def sensor(self, name: str) -> np.ndarray:
        """Sensor ``name`` for all simulations, [N, dim] (a copy)."""
        return np.array(self.batch.sensordata[:, self.idx.sensors[name]])

    # ------------------------------------------------------------ reset

    def set_objects(self, ids: np.ndarray, params: dict[str, np.ndarray]) -> None:
        """Write the true object model (mass, width, height, mu_s, mu_k) of sims ``ids``."""
        g, body = self.idx.obj_geom, self.idx.obj_body
        arrays = self._object_arrays(params)
        self._geom_size[ids, g] = arrays["geom_size"]
        self._geom_aabb[ids, g] = arrays["geom_aabb"]
        self._geom_rbound[ids, g] = arrays["geom_rbound"]
        self._body_mass[ids, body] = arrays["body_mass"]
        self._body_inertia[ids, body] = arrays["body_inertia"]
        self._set_object_host(ids, params)
        self._geom_solref[ids, g, 1] = self._damping_ratio(self.restitution[ids])
        self._geom_friction[ids, g, 0] = params["mu_s"]
        self.batch.set_const(ids)

    def reset(self, ids: np.ndarray, q0: np.ndarray) -> None:
        """Put sims ``ids`` at joints ``q0`` [n, 3], at rest, the object centred on the tray."""
        b = self.batch
        b.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[ids[:, None], self.idx.arm_qpos[None, :]] = q0
        self.qpos[ids[:, None], self.idx.obj_qpos[None, :]] = 0.0
        self.qpos[ids, self.idx.obj_qpos[1]] = -1.0  # out of the way while placing
        b.forward(ids, stage=mujoco.mjtStage.mjSTAGE_POS)
        tray = np.array(b.sensordata[ids][:, self.idx.sensors["tray_pos"]])
        self.qpos[ids[:, None], self.idx.obj_qpos[None, :]] = self._placement(ids, q0, tray)
        self.qvel[ids] = 0.0
        self.ctrl[ids] = self.kp[ids] * q0
        self._reset_command_effects(ids, q0)
        self._slipping[ids] = False
        self._geom_friction[ids, self.idx.obj_geom, 0] = self.mu_s[ids]
        b.forward(ids, stage=mujoco.mjtStage.mjSTAGE_ACC)
        self._warn0[ids] = b.warning[ids]

    def on_tray(self) -> np.ndarray:
        """Bool [N]: the object touches or nearly touches the tray (see the module docstring)."""
        return self._on_tray(np.asarray(self.batch.sensordata), np.asarray(self.qpos))

    # ------------------------------------------------------------ step

    def step(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> tuple[SubstepRecord, np.ndarray]:
        """Track the substep commands [N, n_sub, 3] with the PD actuators.

        The physics runs in chunks of at most ``sim.switch_period`` (one ``Batch.rollout``
        call each, commands applied every step, the state recorded after every step);
        between chunks the friction (mu_s / mu_k) switch is updated. Returns the per-substep
        record and a bool [N] of simulations that blew up (NaN state, MuJoCo warnings or
        errors); their state is left for the caller to reset.
        """
        n, n_sub, _ = q_ref.shape
        q_ref, qd_ref = self._filtered(q_ref, qd_ref)
        chunk = self._chunk(n_sub)
        s = self.idx.sensors
        g = self.idx.obj_geom
        failed = np.zeros(n, dtype=bool)
        qpos, qvel, sdata, on_tray = [], [], [], []
        for k0 in range(0, n_sub, chunk):
            ctrl = self._controls(q_ref[:, k0:k0 + chunk], qd_ref[:, k0:k0 + chunk])
            if self._state_effects:
                apply_state_effects(self._state_effects, self._forcerange, self.arm_qd, self._torque_limit)
            self._geom_friction[:, g, 0] = np.where(self._slipping, self.mu_k, self.mu_s)
            if self.drag.any():  # quadratic air drag from the velocity at the chunk's start
                v = self.qvel[:, self.idx.obj_dof[:2]]
                f = -self.drag[:, None] * np.linalg.norm(v, axis=1, keepdims=True) * v
                self._xfrc[:, self.idx.obj_body, 0] = f[:, 0]
                self._xfrc[:, self.idx.obj_body, 2] = f[:, 1]
            try:
                out = self.batch.rollout(chunk, control=ctrl, control_spec=CTRL_SPEC, record=RECORD)
            except mujoco.batch.SimulationError as err:
                failed[err.ids] = True
                out = {name: np.repeat(np.asarray(self.batch.bind(name))[:, None], chunk, 1) for name in RECORD}
            qpos.append(out["qpos"])
            qvel.append(out["qvel"])
            sdata.append(out["sensordata"])
            on_tray.append(self._on_tray(out["sensordata"], out["qpos"]))
            rel_vx = np.abs(out["sensordata"][:, -1, s["object_rel_linvel"].start])
            self._slipping = on_tray[-1][:, -1] & (rel_vx > self.cfg.sim.slip_speed)
        qp, qv, sd = np.concatenate(qpos, 1), np.concatenate(qvel, 1), np.concatenate(sdata, 1)
        warn = np.asarray(self.batch.warning)
        failed |= (warn != self._warn0).reshape(n, -1).any(axis=1)
        self._warn0 = np.array(warn, copy=True)
        failed |= ~np.isfinite(self.qpos).all(axis=1) | ~np.isfinite(self.qvel).all(axis=1)
        return self._record(qp, qv, sd, np.concatenate(on_tray, 1)), failed


def make_sim(cfg: EnvConfig, num_envs: int) -> SimBase:
    """The physics of ``env.sim.backend`` for ``num_envs`` simulations."""
    if cfg.sim.backend == "warp":
        from np_throw.envs.warp_physics import WarpSim

        return WarpSim(cfg, num_envs)
    return BatchSim(cfg, num_envs)
