"""The throwing model on MuJoCo Warp (``env.sim.backend: warp``), for GPUs.

The same interface as ``BatchSim`` (numpy in and out, see ``SimBase``), over one MJWarp model
whose per-world fields (object size, bounds, mass, inertia and friction, contact damping, the
arm's gains, friction and payload, torque limits) are batched ``Model`` arrays, and one
``Data`` of N worlds. The state and those fields are torch views of the Warp arrays
(``wp.to_torch``, no copy), so everything inside a step runs on ``env.sim.device``: per policy
step the commands go to the device once and the substep record comes back once; on CUDA each
physics step is one captured graph (``env.sim.warp_graph``). State effects (speed-dependent
torque limits) read the joint speeds on the host once per friction switch.

MJWarp computes in float32 where ``mujoco.batch`` uses float64: one step from the same state
agrees to ~1e-6 in qpos, contacts made or broken in that step aside (tests/test_warp.py).
A world fails when its state is not finite or beyond MuJoCo's 1e10 bound, or when its
contacts or constraints overflow ``env.sim.warp_nconmax`` / ``warp_njmax``.

On the CPU device (``env.sim.device: cpu``) it is for development and the parity tests: the
first step compiles the kernels for about a minute (cached under ``WARP_CACHE_PATH``).
"""

from __future__ import annotations

import numpy as np
import torch

from np_throw.envs.config import EnvConfig
from np_throw.envs.effects import ARM_FIELDS, ModelParams
from np_throw.envs.physics import SimBase, SubstepRecord, apply_state_effects

MAX_VALUE = 1e10  # MuJoCo's mjMAXVAL: a state beyond it is a blow-up
OBJECT_FIELDS = ("geom_size", "geom_aabb", "geom_rbound", "geom_friction", "geom_solref", "body_mass",
                 "body_inertia")
DERIVED_FIELDS = ("body_subtreemass", "body_invweight0", "dof_invweight0", "actuator_acc0")  # set_const's
BATCHED = (*OBJECT_FIELDS, *ARM_FIELDS, *DERIVED_FIELDS, "actuator_forcerange")


def import_warp():  # noqa: ANN201
    """``(warp, mujoco_warp)``, or an ImportError that says how to install them."""
    try:
        import warp

        warp.config.log_level = warp.LOG_WARNING  # before Warp initializes: no banner, no module load lines
        import mujoco_warp
    except ImportError as err:
        raise ImportError(f"env.sim.backend=warp needs MuJoCo Warp: pip install -e \".[gpu]\" ({err})") from err
    return warp, mujoco_warp


class WarpSim(SimBase):
    """N simulations of the throwing model stepped by MuJoCo Warp on ``env.sim.device``."""

    def __init__(self, cfg: EnvConfig, num_envs: int):
        super().__init__(cfg, num_envs)
        wp, mjw = import_warp()
        self._wp, self._mjw = wp, mjw
        s, n = cfg.sim, self.num_envs
        self.device = torch.device(s.device)
        if self.device.type == "cuda":
            if not torch.cuda.is_available():
                raise RuntimeError(f"env.sim.device={s.device}: no CUDA device is visible to torch")
            if self.device.index is None:  # plain "cuda": torch's current device, named for Warp
                self.device = torch.device("cuda", torch.cuda.current_device())
        self._wp_device = wp.get_device(str(self.device))
        self._stream = wp.stream_from_torch(torch.cuda.current_stream(self.device)) \
            if self.device.type == "cuda" else None
        with self._scope():
            self._m = mjw.put_model(self.model, batch_sizes={name: n for name in BATCHED})
            self._d = mjw.make_data(self.model, nworld=n, nconmax=s.warp_nconmax, njmax=s.warp_njmax)
        view = wp.to_torch
        m, d = self._m, self._d
        self._qpos, self._qvel, self._ctrl = view(d.qpos), view(d.qvel), view(d.ctrl)
        self._sd, self._xfrc, self._overflow = view(d.sensordata), view(d.xfrc_applied), view(d.overflow)
        self._fields = {name: view(getattr(m, name)) for name in BATCHED}
        self._slipping = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._apply_effects(cfg, n)
        self._graph = None
        if self.device.type == "cuda" and s.warp_graph:
            self.capture()

    def capture(self) -> None:
        """Capture one physics step as a Warp graph, launched in place of ``mujoco_warp.step``
        from then on: on CUDA at construction (``env.sim.warp_graph``); the CPU device can
        capture too (its first capture compiles for ~2 min), which the tests use."""
        wp = self._wp
        with self._scope(), wp.ScopedCapture(device=self._wp_device, stream=self._stream,
                                             force_module_load=True) as capture:
            self._mjw.step(self._m, self._d)
        self._graph = capture.graph

    def _scope(self):  # noqa: ANN202
        """Warp's device (and on CUDA torch's stream) for the calls inside."""
        wp = self._wp
        return wp.ScopedStream(self._stream) if self._stream is not None else wp.ScopedDevice(self._wp_device)

    def _tensor(self, x: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x), dtype=dtype, device=self.device)

    def _set_const(self) -> None:
        """Recompute what the mass, inertia and geom sizes fix (subtree masses, bounds, inverse weights)."""
        g = self._mjw.SetConstGroup
        with self._scope():
            self._mjw.set_const(self._m, self._d, groups=g.FIXED | g.INERT0, restore=False)

    def _write_model_params(self, params: ModelParams) -> None:
        for name, values in self._model_param_arrays(params).items():
            self._fields[name].copy_(self._tensor(values))
        self._set_const()

    # ------------------------------------------------------------ state access

    @property
    def qpos(self) -> np.ndarray:
        """Joint positions [N, nq] (a host copy)."""
        return self._qpos.double().cpu().numpy()

    @property
    def qvel(self) -> np.ndarray:
        """Joint velocities [N, nv] (a host copy)."""
        return self._qvel.double().cpu().numpy()

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite every simulation's joint positions [N, nq] and velocities [N, nv]."""
        self._qpos.copy_(self._tensor(qpos))
        self._qvel.copy_(self._tensor(qvel))
        with self._scope():
            self._mjw.forward(self._m, self._d)

    def sensor(self, name: str) -> np.ndarray:
        """Sensor ``name`` for all simulations, [N, dim] (a host copy)."""
        return self._sd[:, self.idx.sensors[name]].double().cpu().numpy()

    def on_tray(self) -> np.ndarray:
        """Bool [N]: the object touches or nearly touches the tray (see ``np_throw.envs.physics``)."""
        return self._on_tray(self._sd.double().cpu().numpy(), self.qpos)

    # ------------------------------------------------------------ reset

    def set_objects(self, ids: np.ndarray, params: dict[str, np.ndarray]) -> None:
        """Write the true object model (mass, width, height, mu_s, mu_k) of sims ``ids``; the
        derived constants of every world are recomputed, so call ``reset`` for ``ids`` next."""
        ids = np.asarray(ids)
        idt = self._tensor(ids, torch.long)
        g, body = self.idx.obj_geom, self.idx.obj_body
        f = self._fields
        for name, values in self._object_arrays(params).items():
            at = (idt, body if name.startswith("body") else g)
            f[name][at] = self._tensor(values).reshape(f[name][at].shape)  # MJWarp's aabb: [centre, half]
        self._set_object_host(ids, params)
        f["geom_solref"][idt, g, 1] = self._tensor(self._damping_ratio(self.restitution[ids]))
        f["geom_friction"][idt, g, 0] = self._tensor(params["mu_s"])
        self._set_const()

    def reset(self, ids: np.ndarray, q0: np.ndarray) -> None:
        """Put sims ``ids`` at joints ``q0`` [n, 3], at rest, the object centred on the tray."""
        ids = np.asarray(ids)
        idt = self._tensor(ids, torch.long)
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        mask[idt] = True
        kept = self._sd.clone()  # the other worlds keep the sensors of their last step
        arm = self._tensor(self.idx.arm_qpos, torch.long)
        obj = self._tensor(self.idx.obj_qpos, torch.long)
        wp, mjw = self._wp, self._mjw
        with self._scope():
            mjw.reset_data(self._m, self._d, reset=wp.from_torch(mask))
            self._qpos[idt[:, None], arm[None]] = self._tensor(q0)
            self._qpos[idt[:, None], obj[None]] = 0.0
            self._qpos[idt, obj[1]] = -1.0  # out of the way while placing
            mjw.forward(self._m, self._d)
            tray = self._sd[idt][:, self.idx.sensors["tray_pos"]].double().cpu().numpy()
            self._qpos[idt[:, None], obj[None]] = self._tensor(self._placement(ids, q0, tray))
            self._qvel[idt] = 0.0
            self._ctrl[idt] = self._tensor(self.kp[ids] * q0)
            self._reset_command_effects(ids, q0)
            self._slipping[idt] = False
            self._fields["geom_friction"][idt, self.idx.obj_geom, 0] = self._tensor(self.mu_s[ids])
            mjw.forward(self._m, self._d)
        self._sd[~mask] = kept[~mask]
        self._overflow[idt] = 0

    # ------------------------------------------------------------ step

    def _physics_step(self) -> None:
        if self._graph is not None:
            self._wp.capture_launch(self._graph)
        else:
            self._mjw.step(self._m, self._d)

    def run_controls(self, ctrl: torch.Tensor) -> None:
        """Bare physics, the benchmark's baseline: the controls [N, c, nu] (on the device) one
        physics step each, nothing recorded, no friction switch; returns when the device is done."""
        with self._scope():
            for k in range(ctrl.shape[1]):
                self._ctrl.copy_(ctrl[:, k])
                self._physics_step()
        self._wp.synchronize_device(self._wp_device)

    def step(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> tuple[SubstepRecord, np.ndarray]:
        """Track the substep commands [N, n_sub, 3] with the PD actuators (as ``BatchSim.step``:
        the friction switch between chunks of ``sim.switch_period``, the drag from the chunk's
        start). Returns the per-substep record and a bool [N] of failed simulations."""
        n, n_sub, _ = q_ref.shape
        q_ref, qd_ref = self._filtered(q_ref, qd_ref)
        chunk = self._chunk(n_sub)
        s, idx, dev, f32 = self.idx.sensors, self.idx, self.device, torch.float32
        g, body = idx.obj_geom, idx.obj_body
        ctrl = self._tensor(self._controls(q_ref, qd_ref))
        mu_s, mu_k = self._tensor(self.mu_s), self._tensor(self.mu_k)
        hw, hh = self._tensor(self.half_width), self._tensor(self.half_height)
        drag = self._tensor(self.drag) if self.drag.any() else None
        obj_v = self._tensor(idx.obj_dof[:2], torch.long)
        qp = torch.empty(n, n_sub, self.model.nq, dtype=f32, device=dev)
        qv = torch.empty(n, n_sub, self.model.nv, dtype=f32, device=dev)
        sd = torch.empty(n, n_sub, self.model.nsensordata, dtype=f32, device=dev)
        on = torch.empty(n, n_sub, dtype=torch.bool, device=dev)
        friction = self._fields["geom_friction"]
        with self._scope():
            for k0 in range(0, n_sub, chunk):
                if self._state_effects:
                    limits = np.empty((n, self.model.nu, 2))
                    apply_state_effects(self._state_effects, limits, self.arm_qd, self._torque_limit)
                    self._fields["actuator_forcerange"].copy_(self._tensor(limits))
                friction[:, g, 0] = torch.where(self._slipping, mu_k, mu_s)
                if drag is not None:  # quadratic air drag from the velocity at the chunk's start
                    v = self._qvel[:, obj_v]
                    force = -drag[:, None] * v.norm(dim=1, keepdim=True) * v
                    self._xfrc[:, body, 0], self._xfrc[:, body, 2] = force[:, 0], force[:, 1]
                for k in range(k0, k0 + chunk):
                    self._ctrl.copy_(ctrl[:, k])
                    self._physics_step()
                    qp[:, k], qv[:, k], sd[:, k] = self._qpos, self._qvel, self._sd
                part = slice(k0, k0 + chunk)
                on[:, part] = self._on_tray(sd[:, part], qp[:, part], hw, hh)
                rel_vx = sd[:, k0 + chunk - 1, s["object_rel_linvel"].start].abs()
                self._slipping = on[:, k0 + chunk - 1] & (rel_vx > self.cfg.sim.slip_speed)
        state = torch.cat([self._qpos, self._qvel], 1)
        failed = ~torch.isfinite(state).all(1) | (state.abs() > MAX_VALUE).any(1) | (self._overflow != 0)
        self._overflow.zero_()
        # the record is reduced on the device: what crosses to the host is its ~15 numbers per substep
        return self._record(qp, qv, sd, on).to_host(), failed.cpu().numpy()
