"""ThrowEnv: the batched throwing simulation as a TorchRL ``EnvBase``.

Per step (order of hooks):
1. ``"command"`` [N, n_sub, 4, J] (q, qd, qdd, jerk per substep for the active joints, from
   :class:`~np_throw.envs.transforms.JerkIntegrator`) is expanded to all planar joints;
   inactive joints hold their initial angle.
2. the physics (``env.sim.backend``: :class:`~np_throw.envs.physics.BatchSim` or
   :class:`~np_throw.envs.warp_physics.WarpSim`) tracks it with the PD actuators for n_sub
   physics steps, switching the object's friction between mu_s and mu_k on slip.
3. Task functions update the episode outcome, the reward terms and the termination: the
   object on the floor (or, with ``task.end_at_rest``, the outcome decided and the arm at
   rest; with ``task.end_when_clear``, once the outcome is graded), the object on the arm
   (``task.end_on_arm_contact``), arm or tray on the stand or floor, or ``task.horizon`` steps
   (the task's end, a termination); a numerical failure truncates.
4. Observations: ``("policy", "object" | "target")`` (the observed estimate and the target;
   the integrator adds q, qd, qdd and last action) and the privileged ``("critic", ...)``.

The physics speaks numpy and the task torch: each step converts the command once on the way
in and the substep record once on the way out. Code outside the env changes it only through
its hooks: ``stage_reset`` (the next reset's configurations), ``set_reward`` (reward weights),
``set_ranges`` (sampling ranges), ``set_target_focus`` (where training samples targets) and
``record_substeps`` (keep every substep for planning).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from np_throw.envs import sampling, task
from np_throw.envs.config import (
    CONFIG_FIELDS,
    OBJECT_FIELDS,
    PLANAR_JOINTS,
    REWARD_TERMS,
    EnvConfig,
    RewardConfig,
    config_limits,
    load_env_config,
)
from np_throw.envs.physics import SubstepRecord, make_sim
from np_throw.envs.target_focus import TargetFocus
from np_throw.envs.transforms import COMMAND_KEY


@dataclass
class Substeps:
    """A policy step's substep record as torch tensors [N, n_sub, ...] (or [N] where reduced)."""

    obj_xz: torch.Tensor  # m, object x, z
    obj_vxz: torch.Tensor  # m/s
    contact: torch.Tensor  # bool, the object on the tray
    ee_speed: torch.Tensor  # m/s, tray-site speed
    arm_contact: torch.Tensor  # bool, the object touches the robot other than the tray
    floor_contact: torch.Tensor  # bool [N], the object touched the floor in this step
    robot_env_contact: torch.Tensor  # bool [N], arm or tray touched the floor or stand in this step

    @classmethod
    def of(cls, rec: SubstepRecord, failed: np.ndarray) -> tuple[Substeps, torch.Tensor]:
        """The record in torch, and ``failed`` (bool [N]); a blown-up simulation's record is not
        evidence of anything, so its object counts as resting on the tray."""
        if failed.any():
            rec.obj_pos[failed] = np.nan_to_num(rec.obj_pos[failed])
            rec.obj_vel[failed] = 0.0
            rec.tray_contact[failed] = True
        t = torch.from_numpy
        return cls(obj_xz=t(np.ascontiguousarray(rec.obj_pos[..., :2])),
                   obj_vxz=t(np.ascontiguousarray(rec.obj_vel[..., :2])), contact=t(rec.tray_contact),
                   ee_speed=t(rec.ee_speed), arm_contact=t(rec.arm_contact),
                   floor_contact=t(rec.floor_contact.any(1)), robot_env_contact=t(rec.robot_env_contact.any(1))
                   ), t(failed)


@dataclass
class SubstepLog:
    """Every substep of the steps run under ``ThrowEnv.record_substeps``: arrays [N, T, ...]."""

    obj_pos: np.ndarray  # object x, z, pitch
    ee_speed: np.ndarray  # m/s, tray-site speed
    failed: np.ndarray  # bool [N, steps], the simulation blew up in that step
    q_ref: np.ndarray  # [N, T, 3] the tracked planar joint command

    @classmethod
    def join(cls, logs: list[SubstepLog]) -> SubstepLog:
        """One log of consecutive steps' logs."""
        return cls(obj_pos=np.concatenate([x.obj_pos for x in logs], 1),
                   ee_speed=np.concatenate([x.ee_speed for x in logs], 1),
                   failed=np.stack([x.failed for x in logs], 1), q_ref=np.concatenate([x.q_ref for x in logs], 1))


CRITIC_KEYS = {
    "joint_pos": 3, "joint_vel": 3, "ee_pose": 3, "ee_vel": 3, "object_pose_rel": 3,
    "object_vel_rel": 3, "object_true": 5, "thrown": 1, "progress": 1,
}
OUTCOME_KEYS = {
    "success": 1, "crossed": 1, "cross_x": 1, "error": 1, "min_dist": 1, "released": 1,
    "release_time": 1, "release_vel": 2, "num_releases": 1, "max_ee_speed": 1, "arm_hit": 1,
    "clear": 1,
}
BOOL_OUTCOMES = ("success", "crossed", "released", "arm_hit", "clear")  # the outcome keys that are flags


class ThrowEnv(EnvBase):
    """N planar UR5e throwing simulations (see the module docstring for one step).

    Args:
        cfg: an EnvConfig, a YAML path, a dict, or None for ``configs/paper.yaml``.
        num_envs: batch size N.
        seed: seed of the reset distribution.
        device: torch device; default ``cfg.sim.device``.
    """

    def __init__(self, cfg: EnvConfig | str | dict | None = None, num_envs: int = 16, seed: int | None = 0,
                 device: str | torch.device | None = None):
        cfg = load_env_config(cfg)
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        device = torch.device(device or cfg.sim.device)
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.cfg = cfg
        self.num_envs = int(num_envs)
        self.sim = make_sim(cfg, self.num_envs)
        self.active = [PLANAR_JOINTS.index(j) for j in cfg.robot.active_joints]
        self.n_joints = len(self.active)
        self.n_sub = cfg.sim.substeps
        self.dt = cfg.sim.timestep
        self.num_failures = 0  # environments reset after a numerical blow-up
        self._gen = torch.Generator()
        self._gen.manual_seed(0 if seed is None else int(seed))
        n = self.num_envs
        f64 = torch.float64
        self._target = torch.zeros(n, 2, dtype=f64)
        self._obj_true = torch.zeros(n, 5, dtype=f64)
        self._obj_obs = torch.zeros(n, 5, dtype=f64)
        self._hold = torch.zeros(n, 3, dtype=f64)
        self._steps = torch.zeros(n, dtype=torch.long)
        self._prev_xz = torch.zeros(n, 2, dtype=f64)
        self._prev_contact = torch.ones(n, dtype=torch.bool)
        self._outcome = task.Outcome.zeros(n, f64)
        self._decided = torch.zeros(n, dtype=torch.bool)  # the episode's outcome is final
        self._off_steps = torch.zeros(n, dtype=torch.long)  # whole policy steps the object has been off the tray
        self._predicted = torch.zeros(n, dtype=f64)  # m, the ballistic landing error at the last step's end
        self.success_rate = 0.0  # of the recent episodes (reward.scale_penalties_by_success_rate)
        self._counted = torch.zeros(n, dtype=torch.bool)  # the episode's end is in success_rate
        self._staged: TensorDict | None = None
        self.target_focus: TargetFocus | None = None  # set_target_focus (training only)
        self._substeps: list[SubstepLog] | None = None
        self._make_specs()

    # ------------------------------------------------------------ hooks

    def set_reward(self, reward: RewardConfig) -> None:
        """Use the reward weights ``reward`` from the next step on (a training schedule's stage)."""
        self.cfg = dataclasses.replace(self.cfg, reward=reward.validate())

    def set_ranges(self, ranges: dict[str, list[float]]) -> None:
        """Draw the next resets from these sampling ranges (``section.field`` names of
        ``np_throw.envs.sampling.SAMPLING_RANGES``, e.g. ``{"target.r": [1.5, 2.0]}``); the others
        stay as they are."""
        self.cfg = sampling.with_ranges(self.cfg, ranges)

    def set_target_focus(self, focus: TargetFocus | None) -> None:
        """Draw sampled targets from ``focus`` (failure-weighted bins, which the env's ended
        episodes update) instead of uniformly; None: uniform again. Staged targets are unaffected."""
        self.target_focus = focus

    def record_substeps(self, on: bool = True) -> None:
        """Start (clearing what was kept) or stop keeping every substep's record (``substep_log``)."""
        self._substeps = [] if on else None

    def substep_log(self) -> SubstepLog:
        """The substeps kept since ``record_substeps()``, joined over the steps: arrays [N, T, ...]."""
        if not self._substeps:
            raise RuntimeError("no substeps recorded: call record_substeps() before stepping")
        return SubstepLog.join(self._substeps)

    def stage_reset(self, *, q0: torch.Tensor | None = None, target: torch.Tensor | None = None,
                    object: torch.Tensor | None = None, object_obs: torch.Tensor | None = None) -> None:
        """Fix the configuration of the next reset, for all N envs: q0 [N, 3] (planar joints),
        target [N, 2] (r, z), object [N, 5] (true mass, width, height, mu_s, mu_k) and
        object_obs [N, 5] (what the policy observes; default: the estimate of ``object``).
        Fields left out are sampled. Used once, by the next ``reset()``."""
        items = {"q0": q0, "target": target, "object": object, "object_obs": object_obs}
        self._staged = TensorDict({k: self._config_rows(k, v) for k, v in items.items() if v is not None},
                                  batch_size=[self.num_envs])

    def _config_rows(self, key: str, value: object) -> torch.Tensor:
        """A staged configuration part (``q0``, ``target``, ``object`` or ``object_obs``) as
        [N, width] float64, or ValueError naming it: one row for all envs or N rows, finite,
        each field within its physical range (``config_limits``)."""
        part = key.removeprefix("init.")
        names = CONFIG_FIELDS["object" if part == "object_obs" else part]
        width, n = len(names), self.num_envs
        try:
            v = torch.as_tensor(np.asarray(value, dtype=np.float64) if not torch.is_tensor(value) else value,
                                dtype=torch.float64).cpu()
        except (TypeError, ValueError) as err:
            raise ValueError(f"{key}: not an array of numbers ({err})") from None
        if v.shape not in ((width,), (1, width), (n, width)):
            raise ValueError(f"{key}: expected {width} values ({', '.join(names)}) or shape ({n}, {width}) for "
                             f"{n} envs, got shape {tuple(v.shape)}")
        v = v.reshape(-1, width).expand(n, width).clone()
        limits = config_limits(self.cfg)
        for i, name in enumerate(names):
            lo, hi = limits[name]
            col = v[:, i]
            bad = ~torch.isfinite(col) | (col < lo) | (col > hi)
            if bad.any():
                row = int(bad.nonzero()[0])
                raise ValueError(f"{key}.{name} = {float(col[row]):g} (row {row}) is outside its physical range "
                                 f"[{lo:g}, {hi:g}]")
        return v

    # ------------------------------------------------------------ specs

    def _make_specs(self) -> None:
        n, dev, f32 = self.num_envs, self.device, torch.float32
        r = self.cfg.robot
        q_lim = torch.tensor([r.q_limit[i] for i in self.active], dtype=f32)
        lim = torch.stack([q_lim, torch.full_like(q_lim, r.qd_limit), torch.full_like(q_lim, r.qdd_limit),
                           torch.full_like(q_lim, 1e9)])
        high = lim.expand(n, self.n_sub, 4, self.n_joints).clone()
        self.action_spec = Composite(
            {COMMAND_KEY: Bounded(-high, high, shape=high.shape, dtype=f32, device=dev)}, shape=(n,), device=dev
        )

        def comp(keys: dict[str, int], binary: tuple[str, ...] = ()) -> Composite:
            return Composite({k: (Binary(n=d, shape=(n, d), dtype=f32, device=dev) if k in binary
                                  else Unbounded(shape=(n, d), dtype=f32, device=dev)) for k, d in keys.items()},
                             shape=(n,), device=dev)

        self.observation_spec = Composite(
            policy=comp({"object": 5, "target": 2}),
            critic=comp(CRITIC_KEYS, binary=("thrown",)),
            outcome=comp(OUTCOME_KEYS, binary=BOOL_OUTCOMES),
            reward_terms=comp({k: 1 for k in REWARD_TERMS}),
            shape=(n,), device=dev,
        )
        self.reward_spec = Unbounded(shape=(n, 1), dtype=f32, device=dev)
        self.done_spec = Composite(
            {k: Binary(n=1, shape=(n, 1), dtype=torch.bool, device=dev) for k in ("done", "terminated", "truncated")},
            shape=(n,), device=dev,
        )

    # ------------------------------------------------------------ reset

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: object) -> TensorDictBase:
        n = self.num_envs
        mask = None if tensordict is None else tensordict.get("_reset", None)
        mask = torch.ones(n, dtype=torch.bool) if mask is None else mask.reshape(n).cpu().bool()
        ids_t = mask.nonzero().squeeze(-1)
        k = int(ids_t.numel())
        init = None if tensordict is None else tensordict.get("init", None)
        if init is None and self._staged is not None:
            init, self._staged = self._staged, None
        if k:
            self._reset_ids(ids_t, init)
        obs = self._observation(torch.from_numpy(self.sim.on_tray()))
        obs.update(self._done_td(torch.zeros(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool)))
        return obs

    def _reset_ids(self, ids_t: torch.Tensor, init: TensorDictBase | None) -> None:
        """Sample Table I for envs ``ids_t``; entries of ``init`` ([N, ...] tensors under
        ``q0`` [3], ``target`` [2], ``object`` [5], ``object_obs`` [5]) override the draw."""
        k, cfg, gen = int(ids_t.numel()), self.cfg, self._gen
        true, est, target, q0 = sampling.sample_configs(cfg, k, gen)
        if self.target_focus is not None:
            target = self.target_focus.sample(k, gen)
        if init is not None:
            def pick(key: str) -> torch.Tensor | None:
                v = init.get(key, None)
                return None if v is None else self._config_rows(f"init.{key}", v)[ids_t]
            if (v := pick("q0")) is not None:
                q0 = v
            if (v := pick("target")) is not None:
                target = v
            if (v := pick("object")) is not None:
                true = {f: v[:, i] for i, f in enumerate(OBJECT_FIELDS)}
                est = sampling.estimate_objects(cfg, true, gen)
            if (v := pick("object_obs")) is not None:
                est = {f: v[:, i] for i, f in enumerate(OBJECT_FIELDS)}
        ids = ids_t.numpy()
        self.sim.set_objects(ids, {f: true[f].numpy() for f in OBJECT_FIELDS})
        self.sim.reset(ids, q0.numpy())
        self._obj_true[ids_t] = torch.stack([true[f] for f in OBJECT_FIELDS], -1)
        self._obj_obs[ids_t] = torch.stack([est[f] for f in OBJECT_FIELDS], -1)
        self._target[ids_t] = target
        self._hold[ids_t] = q0
        self._steps[ids_t] = 0
        self._prev_xz[ids_t] = torch.from_numpy(self.sim.obj_pos[ids][:, :2].copy())
        self._prev_contact[ids_t] = True
        self._decided[ids_t] = False
        self._off_steps[ids_t] = 0
        self._counted[ids_t] = False
        self._predicted[ids_t] = task.ballistic_error(self._prev_xz[ids_t], torch.zeros(k, 2, dtype=torch.float64),
                                                      target[:, 0], self._z_cross()[ids_t])
        m = torch.zeros(self.num_envs, dtype=torch.bool)
        m[ids_t] = True
        self._outcome.reset(m)

    def _z_cross(self) -> torch.Tensor:
        """The crossing elevation of each env's object [N] (m): the target's, or the highest its
        centre can be while it touches the floor."""
        return torch.maximum(self._target[:, 1], 0.5 * torch.hypot(self._obj_true[:, 1], self._obj_true[:, 2]))

    # ------------------------------------------------------------ step

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = self.num_envs
        cmd = tensordict.get(COMMAND_KEY)
        if tuple(cmd.shape) != (n, self.n_sub, 4, self.n_joints):
            raise ValueError(f"command: expected shape ({n}, {self.n_sub}, 4, {self.n_joints}), got {tuple(cmd.shape)}")
        if not torch.isfinite(cmd).all():
            raise ValueError("command: contains NaN or inf")
        cmd = cmd.detach().to("cpu", torch.float64)
        q_ref = self._hold[:, None, :].expand(n, self.n_sub, 3).clone()
        qd_ref = torch.zeros_like(q_ref)
        q_ref[..., self.active] = cmd[:, :, 0]
        qd_ref[..., self.active] = cmd[:, :, 1]
        raw, failed_np = self.sim.step(q_ref.numpy(), qd_ref.numpy())
        if self._substeps is not None:
            self._substeps.append(SubstepLog(obj_pos=raw.obj_pos.copy(), ee_speed=raw.ee_speed.copy(),
                                             failed=failed_np.copy(), q_ref=q_ref.numpy().copy()))
        rec, failed = Substeps.of(raw, failed_np)
        t0 = self._steps.to(torch.float64) * self.n_sub * self.dt
        was_success = self._outcome.success.clone()
        was_crossed = self._outcome.crossed.clone()
        was_decided = self._decided.clone()
        at_rest_mode = self.cfg.task.end_at_rest
        frozen = ({k: v.clone() for k, v in self._outcome.as_dict().items()}
                  if at_rest_mode and was_decided.any() else None)
        z_cross = self._z_cross()
        task.update_outcome(
            self._outcome, obj_xz=rec.obj_xz, obj_vxz=rec.obj_vxz, contact=rec.contact, prev_xz=self._prev_xz,
            prev_contact=self._prev_contact, ee_speed=rec.ee_speed, target=self._target,
            z_cross=z_cross, t0=t0, dt=self.dt, radius=self.cfg.task.success_radius,
        )
        if frozen is not None:  # a decided outcome stays as it was decided
            self._outcome.keep(was_decided, frozen)
        self._prev_xz = rec.obj_xz[:, -1].clone()
        self._prev_contact = rec.contact[:, -1].clone()
        self._steps += 1
        arm_hit = rec.arm_contact.any(1) & ~failed
        self._outcome.arm_hit |= arm_hit
        graded = self._clear(rec, failed, was_decided, z_cross)
        landed = rec.floor_contact | (arm_hit & self.cfg.task.end_on_arm_contact)
        timeout = self._steps >= self.cfg.task.horizon  # the task's end: terminal, nothing to bootstrap
        last = cmd[:, -1]
        decided = was_decided | self._outcome.crossed | landed | rec.robot_env_contact | timeout | graded
        if at_rest_mode:
            resting = ((last[:, 1].abs() < self.cfg.task.rest_speed).all(-1)
                       & (last[:, 2].abs() < self.cfg.task.rest_acc).all(-1))
            ended = rec.robot_env_contact | (decided & resting) | timeout | graded
        else:
            ended = landed | rec.robot_env_contact | timeout | graded
        terminated = ended & ~failed
        self._decided = decided & ~failed
        # the predicted error, or the outcome's once decided: its decrease is the step's progress
        flight = task.ballistic_error(rec.obj_xz[:, -1], rec.obj_vxz[:, -1], self._target[:, 0], z_cross)
        predicted = torch.where(decided, self._outcome.error.nan_to_num(posinf=1e3), flight)
        progress = torch.where(was_decided | failed, torch.zeros_like(predicted), self._predicted - predicted)
        self._predicted = torch.where(failed, self._predicted, predicted)
        thrown = ~rec.contact[:, -1]
        if not self.cfg.task.thrown_on_arm:
            thrown &= ~rec.arm_contact[:, -1]
        step = task.StepRecord(
            live=~terminated, thrown=thrown, released=self._outcome.released, p_obj=rec.obj_xz[:, -1],
            v_obj=rec.obj_vxz[:, -1], p_target=self._target, qd=last[:, 1], qdd=last[:, 2], jerk=last[:, 3],
            entered=self._outcome.success & ~was_success, crossed_now=self._outcome.crossed & ~was_crossed,
            cross_err=self._outcome.error, decided_now=decided & ~was_decided & ~failed,
            decided_before=was_decided & at_rest_mode, progress=progress,
        )
        terms = task.reward_terms(step, self.cfg.reward, self.cfg.task.success_radius)
        reward = task.total_reward(terms, self.cfg.reward, released=step.released, decided=self._decided,
                                   success_rate=self.success_rate)
        ending = (terminated | failed) & ~self._counted  # an episode stepped past its end counts once
        self._counted |= ending
        if ending.any():  # about the last 4 x num_envs episodes
            w = min(1.0, int(ending.sum()) / (4 * self.num_envs))
            rate = float(self._outcome.success[ending].double().mean())
            self.success_rate = (1 - w) * self.success_rate + w * rate
            if self.target_focus is not None:
                self.target_focus.update(self._target[ending], self._outcome.success[ending])
        on_tray = rec.contact[:, -1]
        if failed.any():
            self.num_failures += int(failed.sum())
            ids = failed.nonzero().squeeze(-1)
            self.sim.reset(ids.numpy(), self._hold[ids].numpy())
            reward = torch.where(failed, torch.zeros_like(reward), reward)
            on_tray = torch.from_numpy(self.sim.on_tray())
        out = self._observation(on_tray)
        rt = out.get("reward_terms")
        for k, v in terms.items():
            rt.set(k, torch.nan_to_num(v).to(torch.float32)[:, None].to(self.device))
        out.set("reward", torch.nan_to_num(reward).to(torch.float32)[:, None].to(self.device))
        out.update(self._done_td(terminated, failed))
        return out

    def _clear(self, rec: Substeps, failed: torch.Tensor, was_decided: torch.Tensor,
               z_cross: torch.Tensor) -> torch.Tensor:
        """Mark the objects off the tray for ``task.clear_steps`` whole steps as clear; with
        ``task.end_when_clear``, grade those still undecided by their ballistic flight and return
        them (their episodes end here), else nothing."""
        t = self.cfg.task
        off = ~rec.contact.any(1)
        self._off_steps = torch.where(off, self._off_steps + 1, torch.zeros_like(self._off_steps))
        clear_now = (self._off_steps >= t.clear_steps) & ~self._outcome.clear & ~failed
        self._outcome.clear |= clear_now
        graded = clear_now & ~was_decided & ~self._outcome.crossed if t.end_when_clear else torch.zeros_like(off)
        if graded.any():
            task.predict_outcome(self._outcome, graded, p_obj=rec.obj_xz[:, -1], v_obj=rec.obj_vxz[:, -1],
                                 target=self._target, z_cross=z_cross, radius=t.success_radius)
        return graded

    def _done_td(self, terminated: torch.Tensor, truncated: torch.Tensor) -> TensorDict:
        n, dev = self.num_envs, self.device
        return TensorDict({
            "terminated": terminated.reshape(n, 1).to(dev),
            "truncated": truncated.reshape(n, 1).to(dev),
            "done": (terminated | truncated).reshape(n, 1).to(dev),
        }, batch_size=[n], device=dev)

    # ------------------------------------------------------------ observation

    def _observation(self, contact: torch.Tensor) -> TensorDict:
        """Observations of the simulations' current state; ``contact`` (bool [N]): the object is on the tray."""
        sim, n = self.sim, self.num_envs
        q, qd, obj, objv, tray_pos, tray_vel, tray_w, rel, relv = (torch.from_numpy(v) for v in (
            sim.arm_q.copy(), sim.arm_qd.copy(), sim.obj_pos.copy(), sim.obj_vel.copy(), sim.sensor("tray_pos"),
            sim.sensor("tray_linvel"), sim.sensor("tray_angvel"), sim.sensor("object_rel_pos"),
            sim.sensor("object_rel_linvel")))
        tray_w = tray_w[:, 1]
        pitch = q.sum(-1)
        critic = {
            "joint_pos": q,
            "joint_vel": qd,
            "ee_pose": torch.stack([tray_pos[:, 0], tray_pos[:, 2], pitch], -1),
            "ee_vel": torch.stack([tray_vel[:, 0], tray_vel[:, 2], tray_w], -1),
            "object_pose_rel": torch.stack([rel[:, 0], rel[:, 2], obj[:, 2] - pitch], -1),
            "object_vel_rel": torch.stack([relv[:, 0], relv[:, 2], objv[:, 2] - qd.sum(-1)], -1),
            "object_true": self._obj_true,
            "thrown": (~contact).to(torch.float64)[:, None],
            "progress": (self._steps.to(torch.float64) / self.cfg.task.horizon)[:, None],
        }
        outc = self._outcome.as_dict()
        outcome = {k: (v if v.dim() == 2 else v[:, None]).to(torch.float64) for k, v in outc.items()}
        outcome["error"] = torch.nan_to_num(outcome["error"], posinf=1e3)
        outcome["min_dist"] = torch.nan_to_num(outcome["min_dist"], posinf=1e3)

        def td(d: dict[str, torch.Tensor]) -> TensorDict:
            return TensorDict({k: torch.nan_to_num(v).to(torch.float32) for k, v in d.items()}, batch_size=[n])

        out = TensorDict({
            "policy": td({"object": self._obj_obs, "target": self._target}),
            "critic": td(critic),
            "outcome": td(outcome),
            "reward_terms": td({k: torch.zeros(n, 1) for k in REWARD_TERMS}),
        }, batch_size=[n])
        return out.to(self.device) if self.device.type != "cpu" else out

    @property
    def generator(self) -> torch.Generator:
        """Draws the episodes' configurations; its state travels with training checkpoints."""
        return self._gen

    def _set_seed(self, seed: int | None) -> int | None:
        self._gen.manual_seed(0 if seed is None else int(seed))
        return seed

    # ------------------------------------------------------------ helpers

    @property
    def initial_joints(self) -> torch.Tensor:
        """Current episodes' initial planar joints [N, 3] (rad), as sampled or staged."""
        return self._hold.clone()

    @property
    def targets(self) -> torch.Tensor:
        """Current episodes' targets [N, 2] (r_t, z_t), m."""
        return self._target.clone()

    @property
    def objects_true(self) -> torch.Tensor:
        """Current episodes' simulated object models [N, 5] (mass, width, height, mu_s, mu_k)."""
        return self._obj_true.clone()

    @property
    def objects_observed(self) -> torch.Tensor:
        """What the policy is told of the objects [N, 5] (same fields)."""
        return self._obj_obs.clone()

    @property
    def policy_dt(self) -> float:
        """Seconds per policy step."""
        return self.n_sub * self.dt
