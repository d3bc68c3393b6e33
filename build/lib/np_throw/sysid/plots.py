"""Plots of system identification: measured vs simulated joints, and residual diagnostics."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from np_throw.envs.config import PLANAR_JOINTS  # noqa: E402
from np_throw.sysid.dataset import Dataset  # noqa: E402
from np_throw.sysid.where import conditions  # noqa: E402

Sim = tuple[np.ndarray, np.ndarray]  # q, qd [L, n, 3]


def plot_fit(ds: Dataset, before: Sim, after: Sim, i: int, path: str | Path) -> None:
    """Measured vs simulated q and qd of log ``i``, per joint, before and after the fix."""
    n = int(ds.mask[i].sum()) + 1
    t = ds.t[i, :n]
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for j, name in enumerate(PLANAR_JOINTS):
        for c, (meas, b, a, unit) in enumerate(((ds.q_meas, before[0], after[0], "rad"),
                                                (ds.qd_meas, before[1], after[1], "rad/s"))):
            ax = axes[j, c]
            ax.plot(t, meas[i, :n, j], "k.", ms=3, label="measured")
            ax.plot(t, b[i, :n, j], "-", color="tab:red", lw=1, label="model before")
            ax.plot(t, a[i, :n, j], "-", color="tab:green", lw=1, label="model after")
            ax.set_ylabel(f"{name} {'q' if c == 0 else 'qd'} [{unit}]")
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"{ds.logs[i].name}: measured vs simulated (held-out)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_residuals(ds: Dataset, before: Sim, after: Sim, path: str | Path) -> None:
    """Position residual over time (all logs) and vs commanded speed, per joint, before / after."""
    cond = conditions(ds)
    m = ds.mask
    fig, axes = plt.subplots(3, 2, figsize=(11, 8))
    for j, name in enumerate(PLANAR_JOINTS):
        for label, (q, _), color in (("before", before, "tab:red"), ("after", after, "tab:green")):
            e = (q - ds.q_meas)[..., j]
            for i in range(len(ds)):
                sel = m[i]
                axes[j, 0].plot(ds.t[i, sel], e[i, sel], "-", color=color, lw=0.6, alpha=0.6,
                                label=label if i == 0 else None)
            axes[j, 1].plot(cond["speed"][..., j][m], e[m], ".", color=color, ms=2, alpha=0.5, label=label)
        axes[j, 0].set_ylabel(f"{name} q error [rad]")
        axes[j, 1].set_xlabel("commanded |qd| [rad/s]" if j == 2 else "")
    axes[0, 0].legend(fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle("residual (simulated - measured): over time and against speed")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
