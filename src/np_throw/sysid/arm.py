"""Batched simulation of the bare arm (no object) tracking physics-rate command streams.

This is the robot half of the throwing model (``np_throw.envs.model`` with
``with_object=False``): the same links, PD actuators and torque limits, stepped by
``mujoco.batch`` with per-simulation gains, joint friction and payload, with the
command effects of ``np_throw.envs.effects`` applied to the reference first and the state
effects (torque limits from the joint speeds) before every 10 ms chunk, as in the env.
"""

from __future__ import annotations

import mujoco
import mujoco.batch  # noqa: F401  (registers mujoco.batch)
import numpy as np

from np_throw.envs.config import PLANAR_JOINTS, EnvConfig
from np_throw.envs.effects import ARM_FIELDS, Effect, ModelParams
from np_throw.envs.model import build_model
from np_throw.envs.physics import apply_state_effects

CTRL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL)
FREE_FLAGS = int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
BARE_FLAGS = FREE_FLAGS | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)

EffectList = list[tuple[Effect, np.ndarray]]  # (effect, parameters [S, k])


def filtered_reference(q_ref: np.ndarray, qd_ref: np.ndarray, effects: EffectList,
                       dt: float) -> tuple[np.ndarray, np.ndarray]:
    """References [S, T, 3] after the command effects of ``effects``, in order (what the servos track)."""
    q_ref, qd_ref = np.asarray(q_ref, dtype=np.float64), np.asarray(qd_ref, dtype=np.float64)
    s, _, j = q_ref.shape
    for eff, p in effects:
        if eff.kind == "command":
            p = np.broadcast_to(np.asarray(p, dtype=np.float64), (s, eff.size(j)))
            state = eff.init_state(q_ref[:, 0].copy(), qd_ref[:, 0].copy(), p, dt)
            q_ref, qd_ref = eff.filter(q_ref, qd_ref, p, state, dt)
    return q_ref, qd_ref


class ArmSim:
    """The arm model at ``cfg.sim.timestep``, run for many parameter sets side by side."""

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg
        self.model = build_model(cfg, with_object=False)
        # the same arm with contacts and sensors off (a fit reads neither), and with the whole
        # constraint pipeline off too for a batch without dry friction (its only other rows are
        # the joint limits, which a log never reaches: checked after the rollout)
        self.free_model = build_model(cfg, with_object=False)
        self.free_model.opt.disableflags |= FREE_FLAGS
        self.bare_model = build_model(cfg, with_object=False)
        self.bare_model.opt.disableflags |= BARE_FLAGS
        jnt = [int(self.model.joint(j).id) for j in PLANAR_JOINTS]
        limited = self.model.jnt_limited[jnt, None].astype(bool)
        self.q_range = np.where(limited, self.model.jnt_range[jnt], [-np.inf, np.inf])  # [3, 2]
        self.dt = float(self.model.opt.timestep)
        self.tray = int(self.model.body("tray").id)
        self.dof = np.array([int(self.model.joint(j).dofadr[0]) for j in PLANAR_JOINTS])
        self.sensors = {self.model.sensor(i).name: int(self.model.sensor(i).adr[0]) for i in range(self.model.nsensor)}
        self._batches: dict[tuple[int, int], tuple] = {}  # (sims, id(model))

    def _batch(self, n: int, model: mujoco.MjModel) -> tuple:
        key = (n, id(model))
        if key not in self._batches:
            b = mujoco.batch.Batch(model, n, self.cfg.sim.nthread, persistent=True)
            self._batches[key] = (b, {f: b.expand(f) for f in (*ARM_FIELDS, "actuator_forcerange")})
        return self._batches[key]

    def simulate(self, q_ref: np.ndarray, qd_ref: np.ndarray, q0: np.ndarray, qd0: np.ndarray,
                 effects: EffectList = ()) -> tuple[np.ndarray, np.ndarray]:
        """Track references [S, T, 3] from joints q0, qd0 [S, 3]; returns q, qd [S, T, 3].

        Entry k of the output is the state after physics step k, i.e. at t0 + (k + 1) dt, when
        the reference entry k is applied at t0 + k dt. ``effects`` are applied in order.
        """
        out = self._run(q_ref, qd_ref, q0, qd0, effects, ("qpos", "qvel"), contacts=False)
        return out["qpos"], out["qvel"]

    def hits_environment(self, q_ref: np.ndarray, qd_ref: np.ndarray, q0: np.ndarray) -> np.ndarray:
        """Bool [S]: the arm or tray touches the floor or the stand while tracking the references."""
        out = self._run(q_ref, qd_ref, q0, np.zeros_like(q0), (), ("sensordata",), contacts=True)
        sd = out["sensordata"]
        cols = [self.sensors[n] for n in ("robot_floor_contact", "robot_stand_contact")]
        return (sd[..., cols] > 0).any(axis=(1, 2))

    def _run(self, q_ref: np.ndarray, qd_ref: np.ndarray, q0: np.ndarray, qd0: np.ndarray,
             effects: EffectList, record: tuple[str, ...], contacts: bool) -> dict[str, np.ndarray]:
        s, t, j = q_ref.shape
        params = ModelParams.nominal(self.cfg.robot.stiffness, self.cfg.robot.damping, s)
        q_ref, qd_ref = filtered_reference(q_ref, qd_ref, effects, self.dt)
        state_effects = []
        for eff, p in effects:
            p = np.broadcast_to(np.asarray(p, dtype=np.float64), (s, eff.size(j)))
            if eff.kind == "state":
                state_effects.append((eff, p))
            elif eff.kind == "model":
                eff.apply(params, p)
        ctrl = params.kp[:, None] * q_ref + params.kd[:, None] * qd_ref
        if contacts:
            return self._rollout(self.model, params, ctrl, q0, qd0, state_effects, record)
        if not params.frictionloss.any():  # no dry friction: try without the constraint pipeline
            out = self._rollout(self.bare_model, params, ctrl, q0, qd0, state_effects, tuple({"qpos", *record}))
            if self._within_limits(out["qpos"]):
                return {name: out[name] for name in record}
        return self._rollout(self.free_model, params, ctrl, q0, qd0, state_effects, record)

    def _within_limits(self, qpos: np.ndarray) -> bool:
        """No joint reached its limit (where the bare model's missing limit would have acted)."""
        q = qpos[..., self.dof]
        return bool(((q > self.q_range[:, 0]) & (q < self.q_range[:, 1])).all())

    def _rollout(self, model: mujoco.MjModel, params: ModelParams, ctrl: np.ndarray, q0: np.ndarray, qd0: np.ndarray,
                 state_effects: EffectList, record: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Step ``model`` with per-sim ``params`` through the controls [S, T, 3] from q0, qd0,
        the state effects applied before every chunk of the env's switch period."""
        s, t, _ = ctrl.shape
        b, views = self._batch(s, model)
        params.write(views, self.dof, self.tray, float(self.model.body_mass[self.tray]),
                     self.model.body_inertia[self.tray])
        limit = np.array(self.model.actuator_forcerange[:, 1])
        views["actuator_forcerange"][:, :, 0], views["actuator_forcerange"][:, :, 1] = -limit, limit
        ids = np.arange(s)
        b.set_const(ids)
        b.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos, qvel = b.bind("qpos"), b.bind("qvel")
        qpos[:] = q0
        qvel[:] = qd0
        b.forward(ids, stage=mujoco.mjtStage.mjSTAGE_ACC)
        if not state_effects:
            return b.rollout(t, control=ctrl, control_spec=CTRL_SPEC, record=record)
        chunk = max(1, int(round(self.cfg.sim.switch_period / self.dt)))  # the env's chunk of physics steps
        parts = []
        for k0 in range(0, t, chunk):
            apply_state_effects(state_effects, views["actuator_forcerange"], qvel[:, self.dof], limit)
            parts.append(b.rollout(min(chunk, t - k0), control=ctrl[:, k0:k0 + chunk], control_spec=CTRL_SPEC,
                                   record=record))
        return {name: np.concatenate([o[name] for o in parts], 1) for name in record}
