"""Training the learned actuator model (``np_throw.envs.actuator_net``) on measured logs.

Diagnose's fix of last resort: when the rounds have named what the library can express and the
sparse regression still finds structure in what is left, a small network learns the deficit
the arm keeps behind its command from the training logs, and it is kept only if it shrinks the
held-out gap by ``sysid.min_improvement``, like any effect.

Training target: with the model found so far simulated on the training logs (``q_sim``), the
deficit the network must add is ``q_meas - q_sim`` (stiff servos track a shifted reference
one-for-one), position and velocity weighted by ``pos_scale`` / ``vel_scale`` as in the fits.
The deficit is integrated over each network period exactly as the filter does (output held,
constant acceleration), unrolled over overlapping windows of the logs, each started from the
deficit measured there, and Adam fits the network end to end.
"""

from __future__ import annotations

import threading

import numpy as np
import torch
from tqdm import tqdm

from np_throw.envs.actuator_net import INPUT_CLIP, N_INPUTS, N_JOINTS, LearnedActuator
from np_throw.sysid.arm import ArmSim, EffectList, filtered_reference
from np_throw.sysid.config import LearnedConfig, SysidConfig
from np_throw.sysid.dataset import Dataset
from np_throw.sysid.fitting import Gap, gap

NOTE = ("a learned actuator model, not a physical effect: it reproduces how this robot follows its "
        "commands in the logs it was trained on and names no cause")


def _std(x: np.ndarray, floor: float) -> np.ndarray:
    """Per-joint standard deviation over all but the last axis, at least ``floor``."""
    return np.maximum(x.reshape(-1, x.shape[-1]).std(axis=0), floor)


def _at(ds: Dataset, y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per log, the sampled y [L, n, 3] linearly interpolated at times t [N] (held outside the log)."""
    out = np.zeros((len(ds), len(t), 3))
    for i in range(len(ds)):
        m = ds.mask[i].copy()
        m[0] = True  # the first sample is where the simulation starts (no deficit yet)
        for j in range(3):
            out[i, :, j] = np.interp(t, ds.t[i, m], y[i, m, j])
    return out


class Cancelled(Exception):
    """The training was stopped by its ``stop`` event (its result is no longer wanted)."""


def train_actuator(ds: Dataset, model: EffectList, q_sim: np.ndarray, qd_sim: np.ndarray, cfg: LearnedConfig,
                   pos_scale: float, vel_scale: float, progress: bool = True,
                   stop: threading.Event | None = None) -> LearnedActuator:
    """Fit a learned actuator on the logs ``ds``, where ``q_sim``, ``qd_sim`` [L, n, 3] are the
    samples of ``model`` simulated on them (the network is the last filter after ``model``'s
    command effects). Training unrolls the network over overlapping windows of ``cfg.window``
    seconds, each started from the deficit measured there, all windows in one batch. Raises
    ``Cancelled`` when ``stop`` is set."""
    q_ref, qd_ref = filtered_reference(ds.q_ref, ds.qd_ref, model, ds.dt)
    every = max(1, int(round(cfg.period / ds.dt)))
    h = every * ds.dt
    idx = np.arange(0, q_ref.shape[1], every)
    tb = idx * ds.dt  # the network's update times
    qd_b = qd_ref[:, idx]
    qdd_b = (qd_b - qd_ref[:, np.maximum(idx - 1, 0)]) / ds.dt
    tq, tqd = _at(ds, ds.q_meas - q_sim, tb), _at(ds, ds.qd_meas - qd_sim, tb)  # the deficit to learn [L, N, 3]
    inside = (tb[None] <= ds.t.max(axis=1, keepdims=True)).astype(float)  # [L, N] within the log
    lead = np.broadcast_to(np.abs(qdd_b).max(axis=2, keepdims=True), qdd_b.shape)  # the leading joint's
    in_scale = np.stack([_std(qd_b, 0.1), _std(qdd_b, 1.0), _std(tq, 1e-3), _std(tqd, 1e-2),
                         _std(lead, 1.0)])  # [5, 3], actuator_net.FEATURES x joint
    out_scale = _std(np.diff(tqd, axis=1) / h, 0.1)  # [3] rad/s^2
    w = min(max(2, int(round(cfg.window / h))), len(idx) - 1)
    starts = np.arange(0, len(idx) - w, max(1, w // 2))
    lo = np.repeat(np.arange(len(ds)), len(starts))
    st = np.tile(starts, len(ds))
    win = st[:, None] + np.arange(w + 1)[None]  # [B, w + 1] periods of each window

    def pick(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(a[lo[:, None], win])

    qd_t, qdd_t, lead_t, tq_t, tqd_t = pick(qd_b), pick(qdd_b), pick(lead), pick(tq), pick(tqd)
    m_t = pick(inside)[..., None]
    scale, out_h = torch.as_tensor(in_scale.T.copy()), torch.as_tensor(out_scale * h)  # [3, 5], [3]
    eye = torch.eye(N_JOINTS, dtype=torch.float64).expand(len(lo), -1, -1)
    n_valid = float(m_t[:, 1:].sum()) * 3 * 2

    torch.manual_seed(cfg.seed)
    sizes = [N_INPUTS, *[int(x) for x in cfg.hidden], 1]
    linears = [torch.nn.Linear(sizes[k], sizes[k + 1], dtype=torch.float64) for k in range(len(sizes) - 1)]
    torch.nn.init.zeros_(linears[-1].weight)  # start at "no effect"
    torch.nn.init.zeros_(linears[-1].bias)
    params = [p for m in linears for p in m.parameters()]
    opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.iterations)

    def net(y: torch.Tensor) -> torch.Tensor:  # tanh layers, called as functions (no module overhead)
        for m in linears[:-1]:
            y = torch.tanh(torch.nn.functional.linear(y, m.weight, m.bias))
        return torch.nn.functional.linear(y, linears[-1].weight, linears[-1].bias)

    def loss_fn() -> torch.Tensor:
        dq, dqd = tq_t[:, 0], tqd_t[:, 0]
        dqs, dqds = [], []
        for n in range(w):
            x = torch.stack([qd_t[:, n], qdd_t[:, n], dq, dqd, lead_t[:, n]], dim=2)  # actuator_net.features
            z = torch.clamp(x / scale, -INPUT_CLIP, INPUT_CLIP)  # [B, joint, feature]
            a_h = net(torch.cat([z, eye], -1))[..., 0] * out_h  # the acceleration times h
            dq = dq + (dqd + 0.5 * a_h) * h
            dqd = dqd + a_h
            dqs.append(dq)
            dqds.append(dqd)
        # the error of the whole unroll at once (a few large autograd nodes, not a dozen per period)
        e = (((torch.stack(dqs, 1) - tq_t[:, 1:]) / pos_scale) ** 2
             + ((torch.stack(dqds, 1) - tqd_t[:, 1:]) / vel_scale) ** 2)
        return (e * m_t[:, 1:]).sum() / n_valid

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny matrices: one thread is fastest, and leaves the cores to others
    try:
        for _ in tqdm(range(cfg.iterations), desc="learned actuator", disable=not progress, leave=False):
            if stop is not None and stop.is_set():
                raise Cancelled
            opt.zero_grad()
            loss = loss_fn()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            sched.step()
    finally:
        torch.set_num_threads(threads)
    weights = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in linears]
    return LearnedActuator(weights, in_scale, out_scale, h)


def learn_actuator(train: Dataset, test: Dataset, sim: ArmSim, model: EffectList, sc: SysidConfig,
                   progress: bool = True, stop: threading.Event | None = None,
                   ) -> tuple[LearnedActuator | None, Gap, dict]:
    """Train a learned actuator on ``train`` on top of ``model`` and score it on ``test``; the
    network when it shrinks the held-out gap by ``sc.min_improvement`` (else None), the held-out
    gap with it, and its report entry. ``stop``: see ``train_actuator``."""
    _, q_tr, qd_tr = gap(train, sim, model, sc)
    net = train_actuator(train, model, q_tr, qd_tr, sc.learned, sc.pos_scale, sc.vel_scale, progress, stop)
    g0 = gap(test, sim, model, sc)[0]
    g1 = gap(test, sim, model + [(net, np.zeros(0))], sc)[0]
    rel = 1.0 - g1.combined / g0.combined if g0.combined > 0 else 0.0
    accepted = rel >= sc.min_improvement
    return (net if accepted else None), g1, {
        "trained": True, "accepted": bool(accepted), "heldout_gap_before": g0.as_dict(),
        "heldout_gap": g1.as_dict(), "heldout_improvement": rel, "threshold": sc.min_improvement,
        "period_s": net.period, "hidden": list(sc.learned.hidden), "note": NOTE}
