"""Where the gap is: residuals per joint, per time window and per operating condition."""

from __future__ import annotations

import numpy as np

from np_throw.envs.config import PLANAR_JOINTS
from np_throw.sysid.config import SysidConfig
from np_throw.sysid.dataset import Dataset

REVERSAL_WINDOW = 0.1  # s: a sample is "near a reversal" when the commanded velocity of its
# joint changes sign within this time


def conditions(ds: Dataset) -> dict[str, np.ndarray]:
    """Operating condition of every sample, [L, n, 3]: |qd_cmd|, |qdd_cmd|, near-reversal flag,
    direction of motion and joint angle."""
    speed = np.abs(ds.qd_cmd)
    acc = np.zeros_like(ds.qd_cmd)
    near = np.zeros(ds.qd_cmd.shape, dtype=bool)
    for i in range(len(ds)):
        m = int(ds.mask[i].sum()) + 1
        t = ds.t[i, :m]
        acc[i, :m] = np.abs(np.gradient(ds.qd_cmd[i, :m], t, axis=0))
        sign = np.sign(ds.qd_cmd[i, :m])
        for j in range(3):
            flips = t[1:][sign[1:, j] * sign[:-1, j] < 0]
            if len(flips):
                near[i, :m, j] = np.min(np.abs(t[:, None] - flips[None]), axis=1) < REVERSAL_WINDOW
    return {"speed": speed, "acceleration": acc, "reversal": near, "direction": ds.qd_cmd >= 0, "q": ds.q_cmd}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def where(ds: Dataset, q: np.ndarray, qd: np.ndarray, cfg: SysidConfig, top: int = 5) -> dict:
    """The report's ``where`` section for simulated q, qd [L, n, 3] against ``ds``."""
    eq, eqd = ds.errors(q, qd)
    e = np.sqrt(0.5 * ((eq / cfg.pos_scale) ** 2 + (eqd / cfg.vel_scale) ** 2))  # combined, per sample
    m = ds.mask
    cond = conditions(ds)
    total = float((e[m] ** 2).sum())
    joints = []
    for j, name in enumerate(PLANAR_JOINTS):
        joints.append({"joint": name, "pos_rms_rad": _rms(eq[..., j][m]), "vel_rms_rad_s": _rms(eqd[..., j][m]),
                       "share": float((e[..., j][m] ** 2).sum() / total) if total > 0 else 0.0})
    joints.sort(key=lambda d: -d["share"])

    windows = []
    for i, log in enumerate(ds.logs):
        t = ds.t[i]
        n = int(m[i].sum()) + 1
        for t0 in np.arange(0.0, t[n - 1], cfg.window):
            sel = m[i] & (t >= t0) & (t < t0 + cfg.window)
            if not sel.any():
                continue
            for j, name in enumerate(PLANAR_JOINTS):
                windows.append({
                    "log": log.name, "joint": name, "t_start": float(t0), "t_end": float(t0 + cfg.window),
                    "share": float((e[i, sel, j] ** 2).sum() / total) if total > 0 else 0.0,
                    "pos_rms_rad": _rms(eq[i, sel, j]), "vel_rms_rad_s": _rms(eqd[i, sel, j]),
                    "mean_speed": float(cond["speed"][i, sel, j].mean()),
                    "max_acceleration": float(cond["acceleration"][i, sel, j].max()),
                    "reversal": bool(cond["reversal"][i, sel, j].any()),
                    "mean_q": float(cond["q"][i, sel, j].mean()),
                })
    windows.sort(key=lambda d: -d["share"])

    by_condition = {}
    for j, name in enumerate(PLANAR_JOINTS):
        ej = e[..., j][m]
        out = {}
        for key in ("speed", "acceleration", "q"):
            c = cond[key][..., j][m]
            edges = np.quantile(c, [1 / 3, 2 / 3])
            bins = np.digitize(c, edges)
            label = ("low", "mid", "high")
            out[key] = {label[b]: _rms(ej[bins == b]) for b in range(3)}
        rev = cond["reversal"][..., j][m]
        out["reversal"] = {"near": _rms(ej[rev]), "away": _rms(ej[~rev])}
        d = cond["direction"][..., j][m]
        out["direction"] = {"positive": _rms(ej[d]), "negative": _rms(ej[~d])}
        by_condition[name] = out
    return {"joints": joints, "windows": windows[:top], "conditions": by_condition,
            "summary": _summary(joints, windows[:top], by_condition)}


def _summary(joints: list[dict], windows: list[dict], cond: dict) -> str:
    j = joints[0]
    c = cond[j["joint"]]
    notes = []
    for key, word in (("speed", "fast motion"), ("acceleration", "high acceleration")):
        ratio = c[key]["high"] / max(c[key]["low"], 1e-12)
        if ratio > 1.5:
            notes.append(f"{word} ({ratio:.1f}x the gap of the slowest third)")
    rev = c["reversal"]["near"] / max(c["reversal"]["away"], 1e-12)
    if rev > 1.5:
        notes.append(f"direction reversals ({rev:.1f}x)")
    text = f"{j['joint']} carries {100 * j['share']:.0f} % of the gap"
    if notes:
        text += "; it grows with " + ", ".join(notes)
    if windows:
        w = windows[0]
        what = "reversing" if w["reversal"] else f"moving at {w['mean_speed']:.2f} rad/s"
        text += (f"; worst window {w['log']} {w['t_start']:.1f}-{w['t_end']:.1f} s on {w['joint']} "
                 f"({100 * w['share']:.1f} % of the gap, {what}, up to {w['max_acceleration']:.0f} rad/s^2)")
    return text
