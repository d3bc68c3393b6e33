"""After the named effects: look for the form of whatever term the model still misses in the data.

The acceleration the model misses, ``r = d/dt (qd_meas - qd_sim)`` per joint at the logged
samples, is regressed on a library of physically named features of the command and the
measured state (tracking errors, speed, Coulomb and quadratic-drag shapes, the commanded
acceleration, and the same gated by the command sitting at its velocity clip) by
sequentially thresholded least squares (STLSQ, the method of SINDy / PySINDy: least squares on
standardized features, small coefficients set to zero, refit, repeat). The few terms that
survive are reported as an equation in physical units, with the share of the residual
variance they explain on held-out logs and a sentence saying what such a term means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from np_throw.envs.config import PLANAR_JOINTS
from np_throw.sysid.dataset import Dataset

# name -> (what the term means when it survives)
MEANINGS = {
    "e_q": "a position-error feedback the model lacks (or has too strong): the servo's position gain differs",
    "e_qd": "a velocity-error feedback the model lacks: the arm tracks the velocity command with its own dynamics",
    "qd": "viscous joint friction (a torque proportional to speed)",
    "sign_qd": "Coulomb (dry) joint friction",
    "qd_abs_qd": "a drag that grows with the square of speed",
    "qdd_cmd": "an inertia error (payload or link inertia), or a lag of the acceleration",
    "sat": "a constant push while the command sits at its velocity clip",
    "sat_e_qd": "velocity tracking that changes at the velocity clip: a saturation inside the controller",
    "sat_e_q": "position correction that changes at the velocity clip",
    "one": "a constant torque (gravity or offset error)",
}
SAT_FRACTION = 0.98  # the command is at its clip when |qd_cmd| >= this x robot.qd_limit


@dataclass
class Term:
    """One surviving term of one joint: coefficient in physical units (rad/s^2 per unit)."""

    joint: str
    feature: str
    coef: float

    def text(self) -> str:
        """``+1.23 * e_qd``."""
        return f"{self.coef:+.4g} * {self.feature}"


def finite_diff(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """dy/dt at the samples [n, ...] of times t [n] (central inside, one-sided at the ends)."""
    return np.gradient(y, t, axis=0)


def features(ds: Dataset, qd_limit: float) -> tuple[list[str], list[np.ndarray], list[np.ndarray]]:
    """The feature library per log: names, and per log the features [n_valid, F, 3] and the
    sample times [n_valid]."""
    names = list(MEANINGS)
    feats, times = [], []
    for i in range(len(ds)):
        m = ds.mask[i].copy()
        m[0] = True  # the first sample is valid data (the mask marks only what is compared)
        t = ds.t[i, m]
        q_m, qd_m = ds.q_meas[i, m], ds.qd_meas[i, m]
        q_c, qd_c = ds.q_cmd[i, m], ds.qd_cmd[i, m]
        qdd_c = finite_diff(t, qd_c)
        e_q, e_qd = q_c - q_m, qd_c - qd_m
        sat = (np.abs(qd_c) >= SAT_FRACTION * qd_limit).astype(float)
        cols = {"e_q": e_q, "e_qd": e_qd, "qd": qd_m, "sign_qd": np.tanh(qd_m / 0.05), "qd_abs_qd": qd_m * np.abs(qd_m),
                "qdd_cmd": qdd_c, "sat": sat * np.sign(qd_c), "sat_e_qd": sat * e_qd, "sat_e_q": sat * e_q,
                "one": np.ones_like(qd_m)}
        feats.append(np.stack([cols[k] for k in names], axis=1))
        times.append(t)
    return names, feats, times


def residual_acceleration(ds: Dataset, qd_sim: np.ndarray, times: list[np.ndarray]) -> list[np.ndarray]:
    """Per log, d/dt (qd_meas - qd_sim) at the samples [n_valid, 3]: the acceleration the model misses."""
    out = []
    for i in range(len(ds)):
        m = ds.mask[i].copy()
        m[0] = True
        out.append(finite_diff(times[i], ds.qd_meas[i, m] - qd_sim[i, m]))
    return out


def stlsq(x: np.ndarray, y: np.ndarray, threshold: float = 0.1, ridge: float = 1e-6,
          max_iter: int = 10) -> np.ndarray:
    """Sequentially thresholded least squares: coefficients [F] of y [n] on x [n, F] with
    every coefficient whose standardized size is below ``threshold`` x the largest set to 0."""
    scale = x.std(axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    z = x / scale
    active = np.ones(x.shape[1], dtype=bool)
    coef = np.zeros(x.shape[1])
    for _ in range(max_iter):
        za = z[:, active]
        c = np.linalg.solve(za.T @ za + ridge * len(y) * np.eye(za.shape[1]), za.T @ y)
        coef = np.zeros(x.shape[1])
        coef[active] = c
        keep = np.abs(coef) >= threshold * np.abs(coef).max() if np.abs(coef).max() > 0 else active
        if (keep == active).all():
            break
        active = keep
        if not active.any():
            break
    return coef / scale


def explained(x: np.ndarray, y: np.ndarray, coef: np.ndarray) -> float:
    """Share of y's variance the model x @ coef explains (R^2, may be negative on held-out data)."""
    ss = float(((y - y.mean()) ** 2).sum())
    return 1.0 - float(((y - x @ coef) ** 2).sum()) / ss if ss > 0 else 0.0


def propose(ds: Dataset, qd_sim: np.ndarray, train: list[int], test: list[int], qd_limit: float,
            threshold: float = 0.1, min_r2: float = 0.2) -> dict:
    """Fit the sparse model per joint on the ``train`` logs, score it on the ``test`` logs.

    Returns ``{"joints": {joint: {"terms": [...], "equation": str, "r2_train", "r2_heldout",
    "meaning": [...]}}, "summary": str}``; a joint's proposal counts only when its held-out
    R^2 reaches ``min_r2``."""
    names, feats, times = features(ds, qd_limit)
    acc = residual_acceleration(ds, qd_sim, times)
    out: dict = {"joints": {}, "features": names}
    lines = []
    for j, joint in enumerate(PLANAR_JOINTS):
        xtr = np.concatenate([feats[i][:, :, j] for i in train])
        ytr = np.concatenate([acc[i][:, j] for i in train])
        xte = np.concatenate([feats[i][:, :, j] for i in test])
        yte = np.concatenate([acc[i][:, j] for i in test])
        coef = stlsq(xtr, ytr, threshold)
        terms = [Term(joint, n, float(c)) for n, c in zip(names, coef, strict=True) if c != 0.0]
        r2_tr, r2_te = explained(xtr, ytr, coef), explained(xte, yte, coef)
        eq = f"r_{joint} = " + (" ".join(t.text() for t in terms) if terms else "0")
        counts = r2_te >= min_r2
        out["joints"][joint] = {"terms": [{"feature": t.feature, "coef": t.coef} for t in terms], "equation": eq,
                                "r2_train": r2_tr, "r2_heldout": r2_te, "counts": bool(counts),
                                "meaning": [MEANINGS[t.feature] for t in terms]}
        if counts:
            main = max(terms, key=lambda t: abs(t.coef) * float(np.std(xtr[:, names.index(t.feature)])))
            lines.append(f"{joint}: {eq} (rad/s^2; held-out R^2 {r2_te:.2f}); largest term {main.feature}: "
                         f"{MEANINGS[main.feature]}")
    out["summary"] = "; ".join(lines) if lines else "no sparse term explains the residual on held-out logs"
    return out
