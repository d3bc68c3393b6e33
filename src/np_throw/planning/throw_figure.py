"""``plan --plot``: the planned throw in one figure.

Panels: joint q, qd, qdd and jerk of the three moving UR joints over time, the end-effector
(tray-site) speed (commanded and simulated) with its limit, and the object's path in the
throwing plane with the stand, the tray path, the target and the basket.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backend_bases import FigureCanvasBase  # noqa: E402

from np_throw.ur5e import (  # noqa: E402
    UR_JOINTS,  # noqa: E402
    UR_PLANAR,
    ur_to_planar,
)


def figure_suffixes() -> tuple[str, ...]:
    """The file endings ``plot_throw`` can write: matplotlib's savefig formats (``.png``, ``.pdf``,
    ``.svg``, ...), ``.pgf`` only where its TeX engine is installed."""
    kinds = sorted(FigureCanvasBase.get_supported_filetypes())
    return tuple(f".{k}" for k in kinds if k != "pgf" or shutil.which(matplotlib.rcParams["pgf.texsystem"]))


def plot_throw(result: Any, path: str | Path) -> Path:
    """Draw ``result.best`` (a :class:`~np_throw.planning.plan.PlanResult`) to ``path`` (a
    matplotlib format: ``.png``, ``.pdf``, ``.svg``, ...)."""
    c = result.best
    tr, plan, env = c.trajectory, result.plan_cfg, result.env_cfg
    fig, axes = plt.subplots(3, 2, figsize=(12, 10))
    series = [("q [rad]", tr.q), ("qd [rad/s]", tr.qd), ("qdd [rad/s^2]", tr.qdd), ("jerk [rad/s^3]", tr.jerk)]
    for ax, (label, data) in zip(axes.flat[:4], series, strict=True):
        for j in UR_PLANAR:
            ax.plot(tr.time, data[:, j], label=UR_JOINTS[j], lw=1)
        ax.set_ylabel(label)
        ax.set_xlabel("time [s]")
        if c.outcome["released"]:
            release = float(c.outcome["release_time"])
            ax.axvline(release, color="k", ls=":", lw=0.8, label="release")
            ax.axvline(release + float(c.outcome["settle_time_s"]), color="g", ls="--", lw=0.8, label="at rest")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[0, 1].axhline(plan.safety.qd_limit, color="r", ls="--", lw=0.8)
    axes[0, 1].axhline(-plan.safety.qd_limit, color="r", ls="--", lw=0.8)
    axes[1, 0].axhline(plan.safety.qdd_limit, color="r", ls="--", lw=0.8)
    axes[1, 0].axhline(-plan.safety.qdd_limit, color="r", ls="--", lw=0.8)
    ax = axes[2, 0]
    if c.ee_speed_cmd is not None:
        ax.plot(tr.time, c.ee_speed_cmd, label="commanded", lw=1)
    ax.plot(c.sim_time, c.ee_speed_sim, label="simulated", lw=1)
    ax.axhline(plan.safety.ee_speed_limit, color="r", ls="--", lw=0.8, label="limit")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("end-effector speed [m/s]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[2, 1]
    r_t, z_t = result.target
    rad = env.task.success_radius
    sx, _ = env.robot.stand_size
    ax.add_patch(plt.Rectangle((-sx / 2, 0), sx, env.robot.stand_height, color="0.4", label="stand"))
    ax.axhline(0.0, color="0.2", lw=1)
    from np_throw.planning.geometry import ThrowGeometry

    tray = ThrowGeometry(env, []).tray_position(ur_to_planar(tr.q, plan))
    ax.plot(tray[:, 0], tray[:, 2], color="tab:green", lw=1, label="tray")
    ax.plot(c.obj_pose[:, 0], c.obj_pose[:, 1], color="tab:orange", lw=1.5, label="object")
    ax.plot([r_t - rad, r_t - rad, r_t + rad, r_t + rad], [z_t, 0, 0, z_t], color="tab:blue", lw=2, label="basket")
    ax.plot([r_t], [z_t], "x", color="tab:red", ms=10, label="target")
    ax.set_aspect("equal")
    ax.set_xlim(-0.5, max(r_t + 0.6, float(np.nanmax(c.obj_pose[:, 0])) + 0.2))
    ax.set_ylim(-0.05, max(2.2, float(np.nanmax(c.obj_pose[:, 1])) + 0.2))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.legend(fontsize=8, loc="upper right")
    p = c.predicted(plan)
    fig.suptitle(f"target ({r_t:.2f}, {z_t:.2f}) m, {result.obj.name}: success {p['success']}, "
                 f"error {p['crossing_error_m']:.3f} m, max EE speed {p['max_ee_speed_m_s']:.2f} m/s, "
                 f"{'exported' if result.chosen is not None else 'refused'}")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
