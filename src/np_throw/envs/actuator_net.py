"""A learned actuator model: what the arm does with a command, learned from measured logs.

The fix of last resort when no physical effect of ``np_throw.envs.effects`` explains how the
robot follows its commands (after Hwangbo et al. 2019, "Learning agile and dynamic motor
skills for legged robots", whose actuator network maps command and state history to torque;
position and velocity logs carry no torque, so this one maps to motion). It names no cause.

The model is a deficit the arm keeps behind its command: ``dq``, ``dqd`` (rad, rad/s, per
planar joint), with ``d/dt dq = dqd`` and ``d/dt dqd = net(x)``, where ``x`` holds the joint's
command velocity and acceleration and its deficit, and which joint it is (one network shared by
the joints, as Hwangbo et al.'s is by the actuators: three times the data for the same
weights, and a joint's response learned from what all joints did). It is evaluated every ``period``
seconds and its output held in between (integrated exactly); the servos then track the command
plus the deficit. It runs as the last command filter, the same code in ``np_throw.sysid`` and
in the training env (``env.robot.actuator_model``: the ``.npz`` file ``sysid diagnose`` writes);
``np_throw.sysid.learned`` trains it.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np

from np_throw.envs.effects import Effect, Param

# per joint: its command velocity and acceleration, its deficit, and the largest commanded
# acceleration of any joint (a controller that limits the leading axis couples the joints);
# then the joint's one-hot code
FEATURES = ("qd_cmd", "qdd_cmd", "dq", "dqd", "lead_qdd_cmd")
N_JOINTS = 3
N_INPUTS = len(FEATURES) + N_JOINTS
INPUT_CLIP = 4.0  # normalized inputs are clipped here: the network is not trusted far outside its data


class LearnedActuator(Effect):
    """A learned actuator model (not a physical effect): a small tanh network, shared by the
    joints, from a joint's command velocity and acceleration and its deficit behind the command
    to the deficit's acceleration, evaluated every ``period`` s. Weights and scales (inputs
    [5, 3]: FEATURES x joint; outputs [3]) come from ``np_throw.sysid.learned``."""

    name = "learned_actuator"
    kind = "command"
    summary = "learned actuator model (a network, not a physical effect)"
    params: ClassVar[tuple[Param, ...]] = ()

    def __init__(self, weights: list[tuple[np.ndarray, np.ndarray]], in_scale: np.ndarray,
                 out_scale: np.ndarray, period: float):
        if not weights or weights[0][0].shape[0] != N_INPUTS or weights[-1][0].shape[1] != 1:
            raise ValueError(f"a learned actuator maps {N_INPUTS} inputs ({', '.join(FEATURES)} and the joint) "
                             "to 1 output per joint")
        self.in_scale = np.asarray(in_scale, dtype=np.float64).reshape(len(FEATURES), N_JOINTS)
        self.out_scale = np.asarray(out_scale, dtype=np.float64).reshape(N_JOINTS)
        if period <= 0 or np.any(self.out_scale <= 0) or np.any(self.in_scale <= 0):
            raise ValueError("learned actuator: period, output scales and input scales must be > 0")
        self.weights = [(np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)) for w, b in weights]
        self.period = float(period)

    # ------------------------------------------------------------------ file

    def save(self, path: str | Path) -> Path:
        """Write the model as ``.npz`` (weights, scales, period)."""
        path = Path(path)
        arrays = {f"w{i}": w for i, (w, _) in enumerate(self.weights)}
        arrays |= {f"b{i}": b for i, (_, b) in enumerate(self.weights)}
        np.savez(path, in_scale=self.in_scale, out_scale=self.out_scale, period=self.period,
                 layers=len(self.weights), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> LearnedActuator:
        """Read a model written by :meth:`save` (a clear error for a missing or foreign file)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"learned actuator model {path} does not exist (sysid diagnose writes it)")
        try:
            with np.load(path) as z:
                n = int(z["layers"])
                weights = [(z[f"w{i}"], z[f"b{i}"]) for i in range(n)]
                return cls(weights, z["in_scale"], z["out_scale"], float(z["period"]))
        except (KeyError, ValueError, OSError) as err:
            raise ValueError(f"{path} is not a learned actuator model: {err}") from None

    # ------------------------------------------------------------------ model

    def acceleration(self, x: np.ndarray) -> np.ndarray:
        """The deficit's acceleration [S, 3] (rad/s^2) at features x [S, 5, 3] (physical units)."""
        return self.out_scale * forward(self.weights, inputs(x, self.in_scale))[..., 0]

    def init_state(self, q0: np.ndarray, qd0: np.ndarray, p: np.ndarray, dt: float) -> dict:
        z = np.zeros_like(q0)
        return {"dq": z.copy(), "dqd": z.copy(), "acc": z.copy(), "prev_qd": qd0.copy(),
                "phase": np.zeros(len(q0), dtype=np.int64)}

    def filter(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray, state: dict,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
        every = max(1, int(round(self.period / dt)))
        dq, dqd, acc, prev, phase = (state[k] for k in ("dq", "dqd", "acc", "prev_qd", "phase"))
        out_q, out_qd = np.empty_like(q), np.empty_like(qd)
        for i in range(q.shape[1]):
            due = phase == 0
            if due.any():
                x = features(qd[due, i], (qd[due, i] - prev[due]) / dt, dq[due], dqd[due])
                acc[due] = self.acceleration(x)
            dq = dq + (dqd + 0.5 * acc * dt) * dt
            dqd = dqd + acc * dt
            prev = qd[:, i]
            phase = (phase + 1) % every
            out_q[:, i], out_qd[:, i] = q[:, i] + dq, qd[:, i] + dqd
        state.update(dq=dq, dqd=dqd, acc=acc, prev_qd=prev.copy(), phase=phase)
        return out_q, out_qd


def features(qd: np.ndarray, qdd: np.ndarray, dq: np.ndarray, dqd: np.ndarray) -> np.ndarray:
    """The features [S, 5, 3] (FEATURES x joint) of command qd, qdd and deficit dq, dqd [S, 3]
    (``np_throw.sysid.learned`` builds the same in torch)."""
    lead = np.broadcast_to(np.abs(qdd).max(axis=1, keepdims=True), qdd.shape)
    return np.stack([qd, qdd, dq, dqd, lead], axis=1)


def inputs(x: np.ndarray, in_scale: np.ndarray) -> np.ndarray:
    """Network inputs [S, 3, 8] of features x [S, 5, 3]: each joint's scaled, clipped features
    and its one-hot code (``np_throw.sysid.learned`` builds the same in torch)."""
    z = np.clip(x / in_scale, -INPUT_CLIP, INPUT_CLIP).transpose(0, 2, 1)
    return np.concatenate([z, np.broadcast_to(np.eye(N_JOINTS), (len(z), N_JOINTS, N_JOINTS))], -1)


def forward(weights: list[tuple[np.ndarray, np.ndarray]], h: np.ndarray) -> np.ndarray:
    """The tanh network on inputs h [..., 8] -> [..., 1]."""
    for i, (w, b) in enumerate(weights):
        h = h @ w + b
        if i < len(weights) - 1:
            h = np.tanh(h)
    return h
