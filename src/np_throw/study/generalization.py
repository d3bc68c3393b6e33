"""Table II: success on objects and targets beyond the training distribution.

The YCB objects are boxes or upright cylinders of their approximate published sizes and
masses (the YCB object set's list, Calli et al. 2015; the planar width is the edge along x,
"-Short" the shorter horizontal edge, as in the paper), each with Table I's friction, targets
and start joints. The object-model and target rows widen one Table I range at a time;
friction in the paper's [1, 3] is capped at the env's bound of 2.
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from np_throw.envs.config import EnvConfig  # noqa: E402
from np_throw.study.cells import Cell, markdown_table, summarize_cells  # noqa: E402

LOW = 75.0  # %, the paper highlights rows below this

# name: (shape, width, height, mass, paper %); sizes in m, mass in kg
YCB = {
    "WoodBlock": ("box", 0.085, 0.200, 0.729, 99.83),
    "Chips": ("cylinder", 0.075, 0.250, 0.205, 97.68),
    "Spam": ("box", 0.097, 0.082, 0.370, 99.88),
    "Pitcher": ("cylinder", 0.200, 0.240, 0.178, 99.51),
    "CrackerBox": ("box", 0.158, 0.210, 0.411, 99.90),
    "CrackerBox-Short": ("box", 0.060, 0.210, 0.411, 96.44),
    "MustardBottle": ("box", 0.085, 0.175, 0.603, 99.85),
    "MustardBottle-Short": ("box", 0.050, 0.175, 0.603, 87.04),
    "BleachCleanser": ("box", 0.098, 0.250, 1.131, 99.44),
    "BleachCleanser-Short": ("box", 0.065, 0.250, 1.131, 79.49),
    "PowerDrill": ("box", 0.184, 0.187, 0.895, 95.65),
    "PowerDrill-Short": ("box", 0.057, 0.187, 0.895, 89.28),
}


def ycb_cell(name: str) -> Cell:
    """A YCB object of fixed size and mass."""
    shape, w, h, m, paper = YCB[name]
    return Cell(name, [f"env.object.shape={shape}", f"env.object.width=[{w},{w}]", f"env.object.height=[{h},{h}]",
                       f"env.object.mass=[{m},{m}]"], paper, "YCB objects")


def cells() -> list[Cell]:
    """The rows of Table II, in its order."""
    model = "object model"
    target = "target position"
    return [
        Cell("Cuboids [Training]", [], 98.97, "shapes"),
        Cell("Cylinders", ["env.object.shape=cylinder"], 98.54, "shapes"),
        *(ycb_cell(n) for n in YCB),
        Cell("Mass [0.01-0.1] kg", ["env.object.mass=[0.01,0.1]"], 98.97, model),
        Cell("Mass [1-3] kg", ["env.object.mass=[1.0,3.0]"], 71.92, model),
        Cell("Friction [0.01-0.2]", ["env.object.mu_s=[0.01,0.2]", "env.object.mu_k=[0.01,0.2]"], 87.06, model),
        Cell("Friction [1-2] (paper: [1-3])", ["env.object.mu_s=[1.0,2.0]", "env.object.mu_k=[1.0,2.0]"], 53.93,
             model),
        Cell("Height [1-5] cm", ["env.object.height=[0.01,0.05]"], 96.44, model),
        Cell("Height [25-40] cm", ["env.object.height=[0.25,0.40]"], 79.22, model),
        Cell("Elevation [2-2.5] m", ["env.target.z=[2.0,2.5]"], 81.54, target),
        Cell("Elevation [2.5-3] m", ["env.target.z=[2.5,3.0]"], 30.83, target),
        Cell("Distance [3.5-4] m", ["env.target.r=[3.5,4.0]"], 71.63, target),
        Cell("Distance [4-4.5] m", ["env.target.r=[4.0,4.5]"], 13.13, target),
    ]


def figure(table: pd.DataFrame) -> Figure:
    """Ours beside the paper's, one bar pair per row."""
    fig, ax = plt.subplots(figsize=(8, 0.32 * len(table) + 1.2))
    y = range(len(table))
    ax.barh([i + 0.2 for i in y], table["success_rate"], height=0.4, label="np_throw")
    ax.barh([i - 0.2 for i in y], table["paper"].fillna(0), height=0.4, label="the paper", alpha=0.6)
    ax.axvline(LOW, color="r", lw=0.8, ls="--", label=f"{LOW:.0f} %")
    ax.set_yticks(list(y), table["cell"])
    ax.invert_yaxis()
    ax.set(xlabel="success (%)", xlim=(0, 100), title="Generalization (Table II)")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig


def report(table: pd.DataFrame, episodes: int) -> str:
    """Table II with our numbers beside the paper's; rows below 75 % in bold."""
    t = table[["group", "cell", "success_rate", "paper", "difference"]].copy()
    t["success_rate"] = [f"**{v:.2f}**" if v < LOW else f"{v:.2f}" for v in t["success_rate"]]
    t["paper"] = [f"**{v:.2f}**" if v < LOW else f"{v:.2f}" for v in t["paper"]]
    return (f"# Generalization (Table II): {episodes} episodes per row\n\n"
            f"Success (%), ours beside the paper's; below {LOW:.0f} % in bold.\n\n" + markdown_table(t) + "\n")


def outputs(df: pd.DataFrame, cfg: EnvConfig, seeds: list[int]) -> tuple[pd.DataFrame, Figure, str, dict[str, Any]]:
    """(csv rows, figure, markdown, summary) of the study's episodes."""
    table = summarize_cells(df, cells())
    per_row = int(table["episodes"].iloc[0]) if len(table) else 0
    return table, figure(table), report(table, per_row), {"rows": len(table)}
