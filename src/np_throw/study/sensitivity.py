"""Fig. 6: sensitivity to object-model errors. For each object field the policy is told an
estimate drawn on its own from the field's Table I range while the simulated object keeps its
true value (every other field observed exactly), and success is mapped over (estimate, truth).

The paper finds mass errors hardly matter (the mass cancels in the anti-slip and anti-roll
conditions) and dynamic friction matters most; ``report`` ranks ours the same way: by the
success lost between the bins where the estimate is close to the truth and those where it is
far (more than a third of the range away).
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from np_throw.envs.config import OBJECT_FIELDS, EnvConfig  # noqa: E402
from np_throw.study.cells import Cell, binned, markdown_table  # noqa: E402

BINS = 8


def cells() -> list[Cell]:
    """One cell per object field."""
    return [Cell(f, observe=f, group="estimate error") for f in OBJECT_FIELDS]


def edges(cfg: EnvConfig, field: str) -> np.ndarray:
    lo, hi = getattr(cfg.object, field)
    return np.linspace(lo, max(hi, lo + 1e-9), BINS + 1)


def tables(df: pd.DataFrame, cfg: EnvConfig) -> pd.DataFrame:
    """Per field, success over (estimate bin, true bin)."""
    out = []
    for f in OBJECT_FIELDS:
        d = df[df["cell"] == f]
        rows = binned(d, f"{f}_obs", edges(cfg, f), f, edges(cfg, f))
        rows.insert(0, "field", f)
        out.append(rows.rename(columns={"x_lo": "estimate_lo", "x_hi": "estimate_hi", "y_lo": "true_lo",
                                        "y_hi": "true_hi"}))
    return pd.concat(out, ignore_index=True)


def losses(df: pd.DataFrame, cfg: EnvConfig) -> pd.DataFrame:
    """Per field: success with the estimate near the truth (within a sixth of the range), far from it
    (beyond a third) and the loss between them, largest loss first."""
    rows = []
    for f in OBJECT_FIELDS:
        d = df[df["cell"] == f]
        lo, hi = getattr(cfg.object, f)
        err = (d[f"{f}_obs"] - d[f]).abs() / max(hi - lo, 1e-9)
        near, far = d[err <= 1 / 6]["success"].mean(), d[err > 1 / 3]["success"].mean()
        rows.append({"field": f, "episodes": len(d), "success_rate": round(100 * d["success"].mean(), 2),
                     "near": round(100 * near, 2), "far": round(100 * far, 2), "loss": round(100 * (near - far), 2)})
    return pd.DataFrame(rows).sort_values("loss", ascending=False, ignore_index=True)


def figure(rows: pd.DataFrame, cfg: EnvConfig) -> Figure:
    """One map per field: x the estimate, y the truth."""
    fig, axes = plt.subplots(1, len(OBJECT_FIELDS), figsize=(4.4 * len(OBJECT_FIELDS), 4))
    for ax, f in zip(axes, OBJECT_FIELDS, strict=True):
        e = edges(cfg, f)
        grid = np.full((BINS, BINS), np.nan)
        for r in rows[rows["field"] == f].itertuples():
            grid[np.searchsorted(e, r.true_lo), np.searchsorted(e, r.estimate_lo)] = r.success_rate
        im = ax.imshow(grid, origin="lower", extent=(e[0], e[-1], e[0], e[-1]), aspect="auto", vmin=0, vmax=100)
        ax.plot([e[0], e[-1]], [e[0], e[-1]], "w--", lw=0.8)
        ax.set(xlabel=f"estimated {f}", ylabel=f"true {f}", title=f)
        fig.colorbar(im, ax=ax, label="success (%)")
    fig.tight_layout()
    return fig


def report(loss: pd.DataFrame) -> str:
    """The ranking beside the paper's finding."""
    order = loss["field"].tolist()
    agree_mass = order.index("mass") >= len(order) - 2
    agree_mu_k = order[0] == "mu_k"
    verdict = (f"mass among the two least sensitive fields: {'yes' if agree_mass else 'no'}; "
               f"dynamic friction the most sensitive: {'yes' if agree_mu_k else 'no (' + order[0] + ')'}")
    return ("# Sensitivity to object-model errors (Fig. 6)\n\n"
            "Success (%) with each field's estimate drawn from its Table I range on its own: overall, with the "
            "estimate within 1/6 of the range of the truth (near), beyond 1/3 (far), and the loss between them.\n\n"
            + markdown_table(loss) + "\n\n"
            "The paper: mass errors hardly matter, dynamic friction matters most. Ours: " + verdict + ".\n")


def outputs(df: pd.DataFrame, cfg: EnvConfig, seeds: list[int]) -> tuple[pd.DataFrame, Figure, str, dict[str, Any]]:
    """(csv rows, figure, markdown, summary) of the study's episodes."""
    rows = tables(df, cfg)
    loss = losses(df, cfg)
    return rows, figure(rows, cfg), report(loss), {"ranking": loss["field"].tolist()}
