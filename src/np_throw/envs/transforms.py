"""JerkIntegrator: turns the policy's normalized joint jerk into substep commands.

The integrated robot state ``x = [q, qd, qdd]`` travels in the tensordict under
``("integrator", "x")`` ([N, 3, J], with the raw last action beside it); the transform
writes a copy into the policy observation (``("policy", "q" | "qd" | "qdd" | "last_action")``),
so normalization downstream never touches the integrator's own state. Each step it integrates

    x_{k+1} = A x_k + B a,   A = [[I, dt I, dt^2/2 I], [0, I, dt I], [0, 0, I]],
                              B = [dt^3/6 I, dt^2/2 I, dt I]

at the sim rate over the policy step, clips qd and qdd to their limits after each
substep (where qd is clipped, q follows the clipped velocity and an outward qdd is dropped,
so that the state stays consistent and the rates agree), and hands the base env
``"command"`` [N, n_sub, 4, J] = (q, qd, qdd, jerk).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.transforms import Transform

ACTION_TYPES = ("jerk", "acceleration", "velocity")
STATE_KEY = ("integrator", "x")
RAW_ACTION_KEY = ("integrator", "last_action")
COMMAND_KEY = "command"
ACTION_DTYPE = torch.float32  # the action and command specs' dtype
POLICY_STATE_KEYS = (("policy", "q"), ("policy", "qd"), ("policy", "qdd"))
LAST_ACTION_KEY = ("policy", "last_action")
CLEAR_KEY = ("outcome", "clear")  # the base env's flag: the object is clear of the tray


def transition_matrices(dt: float, n_joints: int,
                        dtype: torch.dtype = torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's A [3J, 3J] and B [3J, J] for step dt."""
    eye = torch.eye(n_joints, dtype=dtype)
    z = torch.zeros_like(eye)
    a = torch.cat([
        torch.cat([eye, dt * eye, 0.5 * dt**2 * eye], 1),
        torch.cat([z, eye, dt * eye], 1),
        torch.cat([z, z, eye], 1),
    ], 0)
    b = torch.cat([dt**3 / 6 * eye, 0.5 * dt**2 * eye, dt * eye], 0)
    return a, b


def brake(qd: torch.Tensor, qdd: torch.Tensor, jerk_limit: float, omega: float = 8.0) -> torch.Tensor:
    """Normalized jerk that brings qd and qdd to zero: j = -(2 w qdd + w^2 qd), clipped."""
    return (-(2 * omega * qdd + omega**2 * qd) / jerk_limit).clamp(-1.0, 1.0)


def integrate(x: torch.Tensor, u: torch.Tensor, dt: float, n_sub: int, qd_limit: float, qdd_limit: float,
              action_type: str = "jerk", braking: torch.Tensor | None = None, brake_omega: float = 0.0,
              jerk_limit: float = 1.0) -> torch.Tensor:
    """Hold ``u`` (physical units) over n_sub substeps of dt from state ``x`` [..., 3, J].

    Returns the command trajectory [..., n_sub, 4, J]: q, qd, qdd and the jerk (the commanded
    jerk; for the other action types the finite difference of qdd), after each substep,
    clipping qd and qdd to +-limits each substep (the module docstring says what happens at
    the velocity limit).
    For "acceleration" u is qdd, for "velocity" u is qd (each then held).
    ``braking`` (bool [...], jerk actions only): rows whose jerk is instead the braking law
    ``brake(qd, qdd, jerk_limit, brake_omega)``, evaluated at every substep.
    """
    q, qd, qdd = x.unbind(-2)
    out = []
    held = u
    for _ in range(n_sub):
        q_prev, qd_prev, qdd_prev = q, qd, qdd
        if braking is not None:
            u = torch.where(braking[..., None], brake(qd, qdd, jerk_limit, brake_omega) * jerk_limit, held)
        if action_type == "jerk":
            q = q + dt * qd + 0.5 * dt**2 * qdd + dt**3 / 6 * u
            qd = qd + dt * qdd + 0.5 * dt**2 * u
            qdd = qdd + dt * u
        elif action_type == "acceleration":
            q = q + dt * qd + 0.5 * dt**2 * u
            qd = qd + dt * u
            qdd = u
        elif action_type == "velocity":
            qdd = (u - qd) / dt
            q = q + dt * u
            qd = u
        else:
            raise ValueError(f"action_type must be one of {ACTION_TYPES}, got {action_type!r}")
        qd_free = qd
        qd = qd.clamp(-qd_limit, qd_limit)
        clipped = qd != qd_free
        # at the velocity limit the position follows the clipped velocity, and an acceleration
        # that pushes further out is dropped, so q, qd, qdd stay consistent at every rate
        q = torch.where(clipped, q_prev + 0.5 * dt * (qd_prev + qd), q)
        qdd = torch.where(clipped & (qdd * qd > 0), torch.zeros_like(qdd), qdd)
        qdd = qdd.clamp(-qdd_limit, qdd_limit)
        j = u if action_type == "jerk" else (qdd - qdd_prev) / dt
        out.append(torch.stack([q, qd, qdd, j.expand_as(q)], dim=-2))
    return torch.stack(out, dim=-3)


class JerkIntegrator(Transform):
    """Integrates normalized joint jerk [-1, 1]^J (x ``jerk_limit``) into substep commands.

    Args:
        dt: integration step (s): the sim timestep (the robot stream is this integration
            subsampled: ``np_throw.planning.trajectory``).
        n_sub: substeps per policy step.
        jerk_limit, qd_limit, qdd_limit: physical limits (rad/s^3, rad/s, rad/s^2).
        joint_index: which of the base env's joints the action drives (its indices into
            ``("critic", "joint_pos")``), used to seed the state at reset.
        action_type: jerk | acceleration | velocity; the action scale is the matching limit.
        brake_omega: when given (jerk actions), envs whose object is clear of the tray
            (``("outcome", "clear")`` of the step's input) ignore the action and brake to rest,
            ``brake`` at every substep (``env.task.brake_when_clear``).
    """

    def __init__(self, dt: float, n_sub: int, jerk_limit: float, qd_limit: float, qdd_limit: float,
                 joint_index: list[int], action_type: str = "jerk",
                 init_key: tuple[str, str] = ("critic", "joint_pos"), brake_omega: float | None = None):
        if action_type not in ACTION_TYPES:
            raise ValueError(f"action_type must be one of {ACTION_TYPES}, got {action_type!r}")
        if brake_omega is not None and (action_type != "jerk" or brake_omega <= 0):
            raise ValueError(f"brake_omega needs jerk actions and a value > 0, got {brake_omega} ({action_type})")
        if dt <= 0 or n_sub < 1:
            raise ValueError(f"dt must be > 0 and n_sub >= 1, got dt={dt}, n_sub={n_sub}")
        super().__init__(in_keys=[], out_keys=[])
        self.dt, self.n_sub = float(dt), int(n_sub)
        self.jerk_limit, self.qd_limit, self.qdd_limit = float(jerk_limit), float(qd_limit), float(qdd_limit)
        self.action_type = action_type
        self.joint_index = list(joint_index)
        self.n_joints = len(self.joint_index)
        self.init_key = init_key
        self.brake_omega = brake_omega
        self.scale = {"jerk": self.jerk_limit, "acceleration": self.qdd_limit, "velocity": self.qd_limit}[action_type]

    # ------------------------------------------------------------ data

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Check and cast the action (before anything is stepped), integrate it into the command."""
        action = tensordict.get("action")
        if action.dtype == torch.bool or action.is_complex():
            raise ValueError(f"action: expected real numbers, got dtype {action.dtype}")
        if action.shape[-1] != self.n_joints:
            raise ValueError(f"action: expected last dim {self.n_joints} (joints), got shape {tuple(action.shape)}")
        if not torch.isfinite(action).all():
            raise ValueError("action: contains NaN or inf")
        action = action.to(ACTION_DTYPE)  # integer or float64 actions: the spec's float32
        tensordict.set("action", action)
        x = tensordict.get(STATE_KEY)
        u = action.to(x.dtype).clamp(-1, 1) * self.scale
        cmd = integrate(x, u, self.dt, self.n_sub, self.qd_limit, self.qdd_limit, self.action_type,
                        self.braking(tensordict), self.brake_omega or 0.0, self.jerk_limit)
        tensordict.set(COMMAND_KEY, cmd.to(ACTION_DTYPE))
        return tensordict

    def braking(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        """The envs that brake this step (bool [...]), or None when none can."""
        clear = tensordict.get(CLEAR_KEY, None) if self.brake_omega is not None else None
        return None if clear is None else clear.squeeze(-1) > 0.5

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        cmd = tensordict.get(COMMAND_KEY)
        x = cmd[..., -1, :3, :].to(tensordict.get(STATE_KEY).dtype)
        next_tensordict.set(STATE_KEY, x)
        applied = tensordict.get("action").clamp(-1, 1)
        braking = self.braking(tensordict)
        if braking is not None:  # the braked envs' mean jerk over the step
            applied = torch.where(braking[..., None], cmd[..., 3, :].mean(-2) / self.scale, applied)
        self._write_obs(next_tensordict, x, applied)  # what was applied
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        q0 = tensordict_reset.get(self.init_key)[..., self.joint_index].to(torch.float64)
        fresh = torch.stack([q0, torch.zeros_like(q0), torch.zeros_like(q0)], dim=-2)
        zero_a = torch.zeros_like(q0, dtype=tensordict_reset.get(self.init_key).dtype)
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        old = tensordict.get(STATE_KEY, None) if tensordict is not None else None
        last = tensordict.get(RAW_ACTION_KEY, None) if tensordict is not None else None
        if mask is not None and old is not None and last is not None:
            m = mask.reshape(*q0.shape[:-1], 1)
            fresh = torch.where(m[..., None], fresh, old)
            zero_a = torch.where(m, zero_a, last)
        tensordict_reset.set(STATE_KEY, fresh)
        self._write_obs(tensordict_reset, fresh, zero_a)
        return tensordict_reset

    def _write_obs(self, td: TensorDictBase, x: torch.Tensor, action: torch.Tensor) -> None:
        dtype = action.dtype
        for i, key in enumerate(POLICY_STATE_KEYS):
            td.set(key, x[..., i, :].to(dtype))
        td.set(LAST_ACTION_KEY, action.clone())
        td.set(RAW_ACTION_KEY, action.clone())

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The state is advanced by the env step, not by a standalone call."""
        return tensordict

    # ------------------------------------------------------------ specs

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        action_spec = input_spec["full_action_spec"]
        cmd = action_spec[COMMAND_KEY]
        batch = cmd.shape[:-3]
        del action_spec[COMMAND_KEY]
        action_spec["action"] = Bounded(-1.0, 1.0, shape=(*batch, self.n_joints), dtype=cmd.dtype, device=cmd.device)
        return input_spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        ref = observation_spec[self.init_key]
        batch, dtype, device = ref.shape[:-1], ref.dtype, ref.device
        observation_spec[STATE_KEY] = Unbounded(shape=(*batch, 3, self.n_joints), dtype=torch.float64, device=device)
        limits = {"q": None, "qd": self.qd_limit, "qdd": self.qdd_limit}
        for key in POLICY_STATE_KEYS:
            lim = limits[key[1]]
            shape = (*batch, self.n_joints)
            observation_spec[key] = (
                Unbounded(shape=shape, dtype=dtype, device=device) if lim is None
                else Bounded(-lim, lim, shape=shape, dtype=dtype, device=device)
            )
        for key in (LAST_ACTION_KEY, RAW_ACTION_KEY):
            observation_spec[key] = Bounded(-1.0, 1.0, shape=(*batch, self.n_joints), dtype=dtype, device=device)
        return observation_spec
