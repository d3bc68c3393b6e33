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
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from np_throw.envs.actuator_net import FEATURES, INPUT_CLIP, N_INPUTS, LearnedActuator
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


@dataclass
class Windows:
    """The training windows of the learned actuator, [B, w + 1, 3] each (period 0 is the
    window's start): the command velocity and acceleration, the leading joint's acceleration,
    the measured deficit and which periods lie within their log ([B, w + 1, 1])."""

    qd: np.ndarray
    qdd: np.ndarray
    lead: np.ndarray
    dq: np.ndarray
    dqd: np.ndarray
    inside: np.ndarray
    scale: np.ndarray  # [3, 5] input scales, joint x actuator_net.FEATURES
    out_h: np.ndarray  # [3] output scale times the period
    h: float  # s, the network's period
    pos_scale: float
    vel_scale: float


def unroll_loss(layers: list[tuple[np.ndarray, np.ndarray]],
                win: Windows) -> tuple[float, list[tuple[np.ndarray, np.ndarray]]]:
    """The training loss of the network ``layers`` ((weight [out, in], bias [out]), tanh between)
    unrolled over the windows from their measured start, and its gradient per layer.

    The deficit is integrated as the filter does (output held over a period, constant
    acceleration); the loss is the weighted squared error of the deficit against the measured
    one at every period after the start. The gradient is back-propagated through the unroll by
    hand (tests/test_sysid.py checks it against torch.autograd): through torch.autograd, a
    100-period unroll of a network this small is a few thousand tiny nodes per step, and the
    step took twice as long."""
    b, w1, j = win.dq.shape
    w, rows = w1 - 1, b * j  # the network sees one row per window and joint
    eye = np.tile(np.eye(j), (b, 1))
    dq, dqd = win.dq[:, 0], win.dqd[:, 0]
    outs, keeps = [], []  # per period: every layer's input (and the last output); the inputs not clipped
    qs, qds = np.empty((b, w, j)), np.empty((b, w, j))
    for n in range(w):
        u = np.stack([win.qd[:, n], win.qdd[:, n], dq, dqd, win.lead[:, n]], axis=2) / win.scale  # FEATURES
        keeps.append(np.abs(u) <= INPUT_CLIP)
        y = np.concatenate([np.clip(u, -INPUT_CLIP, INPUT_CLIP).reshape(rows, -1), eye], axis=1)
        ys = [y]
        for wt, bias in layers[:-1]:
            y = _tanh(y @ wt.T + bias)
            ys.append(y)
        a_h = (y @ layers[-1][0].T + layers[-1][1]).reshape(b, j) * win.out_h  # the acceleration times h
        dq = dq + (dqd + 0.5 * a_h) * win.h
        dqd = dqd + a_h
        qs[:, n], qds[:, n] = dq, dqd
        outs.append(ys)
    m = win.inside[:, 1:]
    n_valid = float(m.sum()) * j * 2
    eq, eqd = (qs - win.dq[:, 1:]) / win.pos_scale, (qds - win.dqd[:, 1:]) / win.vel_scale
    loss = float(((eq**2 + eqd**2) * m).sum() / n_valid)
    gq_all, gqd_all = 2 * eq * m / (win.pos_scale * n_valid), 2 * eqd * m / (win.vel_scale * n_valid)
    grads = [(np.zeros_like(wt), np.zeros_like(bias)) for wt, bias in layers]
    g_q, g_qd = np.zeros((b, j)), np.zeros((b, j))  # d loss / d (dq, dqd) after the period
    for n in reversed(range(w)):
        g_q, g_qd = g_q + gq_all[:, n], g_qd + gqd_all[:, n]
        g = ((0.5 * win.h * g_q + g_qd) * win.out_h).reshape(rows, 1)  # d loss / d network output
        ys = outs[n]
        for k in reversed(range(len(layers))):
            if k < len(layers) - 1:
                g = g * (1.0 - ys[k + 1] ** 2)  # through the tanh
            gw, gb = grads[k]
            gw += g.T @ ys[k]
            gb += g.sum(axis=0)
            g = g @ layers[k][0]
        gu = g[:, :len(FEATURES)].reshape(b, j, -1) * keeps[n] / win.scale
        g_q, g_qd = g_q + gu[..., 2], win.h * g_q + g_qd + gu[..., 3]
    return loss, grads


def _tanh(x: np.ndarray) -> np.ndarray:
    """tanh through exp (numpy's tanh is scalar libm code, 2x slower than its vectorized exp
    here; the two agree to 4e-16)."""
    with np.errstate(over="ignore"):  # exp overflows to inf where tanh is 1 to double precision
        return 1.0 - 2.0 / (np.exp(2.0 * x) + 1.0)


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

    def pick(a: np.ndarray) -> np.ndarray:
        return a[lo[:, None], win]

    windows = Windows(pick(qd_b), pick(qdd_b), pick(lead), pick(tq), pick(tqd), pick(inside)[..., None],
                      in_scale.T.copy(), out_scale * h, h, pos_scale, vel_scale)

    torch.manual_seed(cfg.seed)
    sizes = [N_INPUTS, *[int(x) for x in cfg.hidden], 1]
    linears = [torch.nn.Linear(sizes[k], sizes[k + 1], dtype=torch.float64) for k in range(len(sizes) - 1)]
    torch.nn.init.zeros_(linears[-1].weight)  # start at "no effect"
    torch.nn.init.zeros_(linears[-1].bias)
    params = [p for m in linears for p in m.parameters()]
    opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.iterations)
    layers = [(m.weight.detach().numpy(), m.bias.detach().numpy()) for m in linears]  # views of the parameters
    for _ in tqdm(range(cfg.iterations), desc="learned actuator", disable=not progress, leave=False):
        if stop is not None and stop.is_set():
            raise Cancelled
        _, grads = unroll_loss(layers, windows)
        for p, g in zip(params, (g for pair in grads for g in pair), strict=True):
            p.grad = torch.from_numpy(g)
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        sched.step()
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
