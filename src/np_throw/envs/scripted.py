"""Open-loop throws that need no policy: a segment-wise jerk profile plus a braking law.

``THROW_SEGMENTS`` was found by ``python -m np_throw.tools.find_throw`` (a small cross-entropy search over
piecewise-constant normalized jerk, 4 segments of 3 policy steps per joint, scoring clean
throws: one release, upwards, end-effector below 5 m/s; ``--iters 8 --pop 256``, on the
paper's wrist). From the home pose it releases a 10 cm, 0.5 kg box (mu 0.6) once, at 0.64 s and
3.4 m/s (1.4 m/s forward, 3.1 m/s up), and it crosses the floor 2.26 m from the robot base.
After the profile, a braking law brings the arm
to rest within the jerk limit.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from np_throw.envs.transforms import brake

SEGMENT_STEPS = 3
BRAKE_STEPS = 24  # policy steps of braking the scripts run after a profile
# normalized jerk per segment (rows) and joint (shoulder_lift, elbow, wrist_1)
THROW_SEGMENTS = torch.tensor([
    [0.49, -0.06, 0.3],
    [-0.66, -0.07, 0.22],
    [-0.66, -0.7, 0.08],
    [-0.16, 0.14, -0.01],
])


def segment_action(step: int, segments: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor,
                   jerk_limit: float, segment_steps: int = SEGMENT_STEPS) -> torch.Tensor:
    """The open-loop action at policy step ``step`` for a batch: [N, J].

    ``segments`` is [S, J] (shared) or [N, S, J] (one profile per env), each held for
    ``segment_steps`` policy steps; after the profile, the braking law.
    """
    seg = step // segment_steps
    nseg = segments.shape[-2]
    if seg < nseg:
        a = segments[..., seg, :]
        return a.expand_as(qd).to(qd.dtype).clone()
    return brake(qd, qdd, jerk_limit)


def run_profile(env: EnvBase, segments: torch.Tensor, steps: int, segment_steps: int = SEGMENT_STEPS,
                record: list[TensorDictBase] | None = None, record_keys: Sequence = ("action",),
                **init: torch.Tensor) -> TensorDictBase:
    """Roll the transformed env ``env`` (from ``make_env``) open loop for ``steps`` steps,
    each segment of ``segments`` held for ``segment_steps`` policy steps, then braking.

    ``init`` (q0, target, object, object_obs: [N, ...] or one row) fixes the configuration.
    Returns the last step's ``"next"`` tensordict, whose ``"outcome"`` holds the results; the
    flag ``"ended_early"`` [N] marks episodes that terminated (object on the floor, arm on the
    stand or floor) before the object crossed its crossing elevation. With ``record``, each
    step's ``record_keys`` (e.g. the policy's observations and the action) are appended to it,
    with ``"alive"`` [N] marking the envs whose episode had not ended before that step.
    """
    base = env.base_env
    base.stage_reset(**init)
    td = env.reset()
    n = base.num_envs
    early = torch.zeros(n, dtype=torch.bool)
    ended = torch.zeros(n, dtype=torch.bool)
    for k in range(steps):
        x = td["integrator", "x"]  # raw state (the policy keys may be normalized or stacked)
        td["action"] = segment_action(k, segments, x[:, 1], x[:, 2], base.cfg.robot.jerk_limit,
                                      segment_steps).float()
        if record is not None:
            record.append(td.select(*record_keys).clone().set("alive", ~ended))
        td = env.step(td)
        nxt = td["next"]
        term = nxt["terminated"].squeeze(-1) & ~ended
        early |= term & (nxt["outcome", "crossed"].squeeze(-1) == 0)
        ended |= nxt["done"].squeeze(-1)
        td = nxt.exclude("reward", "done", "terminated", "truncated")
    td.set("ended_early", early)
    return td
