"""Fig. 4: in-distribution success over Table I configurations, as a line over the object's
mass and as 2-D maps over the paper's pairs of configuration variables."""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from np_throw.envs.config import EnvConfig  # noqa: E402
from np_throw.study.cells import Cell, binned, markdown_table  # noqa: E402

PAPER_SUCCESS = 99.0  # %, Sec. V-A: ~99 % over 12,288 configurations (4096 per seed, three seeds)
PAIRS = (("q1", "q3", "start joints (rad)"), ("r_t", "z_t", "target distance / elevation (m)"),
         ("width", "height", "object width / height (m)"), ("mu_s", "mu_k", "static / dynamic friction"))
BINS = 8


def cells() -> list[Cell]:
    """The one cell: the policy's own Table I ranges."""
    return [Cell("table_I", group="in distribution", paper=PAPER_SUCCESS)]


def edges(cfg: EnvConfig, col: str) -> np.ndarray:
    """BINS + 1 bin edges over ``col``'s Table I range."""
    if col in ("q1", "q3"):
        i = 0 if col == "q1" else 1
        c, h = cfg.init.center[i], cfg.init.half_range[i]
        lo, hi = c - h, c + h
    elif col in ("r_t", "z_t"):
        lo, hi = getattr(cfg.target, col[0])
    else:
        lo, hi = getattr(cfg.object, col)
    if hi <= lo:
        hi = lo + 1e-9
    return np.linspace(lo, hi, BINS + 1)


def tables(df: pd.DataFrame, cfg: EnvConfig) -> pd.DataFrame:
    """The study's rows: the mass line, then every pair's 2-D bins (the figure marks N/A where
    a bin would need mu_k > mu_s)."""
    line = binned(df, "mass", edges(cfg, "mass"))
    line.insert(0, "x", "mass")
    line.insert(0, "plot", "mass")
    out = [line]
    for x, y, _ in PAIRS:
        rows = binned(df, x, edges(cfg, x), y, edges(cfg, y))
        rows.insert(0, "y", y)
        rows.insert(0, "x", x)
        rows.insert(0, "plot", f"{x}-{y}")
        out.append(rows)
    return pd.concat(out, ignore_index=True)


def figure(rows: pd.DataFrame, cfg: EnvConfig) -> Figure:
    """The mass line and the four maps."""
    fig, axes = plt.subplots(1, 5, figsize=(22, 4.2))
    line = rows[rows["plot"] == "mass"]
    ax = axes[0]
    ax.plot(0.5 * (line["x_lo"] + line["x_hi"]), line["success_rate"], "o-")
    ax.set(xlabel="object mass (kg)", ylabel="success (%)", ylim=(0, 101), title="success over mass")
    for ax, (x, y, title) in zip(axes[1:], PAIRS, strict=True):
        ex, ey = edges(cfg, x), edges(cfg, y)
        grid = np.full((BINS, BINS), np.nan)
        part = rows[rows["plot"] == f"{x}-{y}"]
        for r in part.itertuples():
            grid[np.searchsorted(ey, r.y_lo), np.searchsorted(ex, r.x_lo)] = r.success_rate
        im = ax.imshow(grid, origin="lower", extent=(ex[0], ex[-1], ey[0], ey[-1]), aspect="auto",
                       vmin=0, vmax=100, cmap="viridis")
        if x == "mu_s":  # the paper's N/A: bins where dynamic friction is above static everywhere
            for i in range(BINS):
                for j in range(BINS):
                    if ey[i] >= ex[j + 1]:
                        ax.text(0.5 * (ex[j] + ex[j + 1]), 0.5 * (ey[i] + ey[i + 1]), "N/A", ha="center",
                                va="center", fontsize=6, color="w")
        ax.set(xlabel=x, ylabel=y, title=title)
        fig.colorbar(im, ax=ax, label="success (%)")
    fig.tight_layout()
    return fig


def report(df: pd.DataFrame, rows: pd.DataFrame, seeds: list[int]) -> str:
    """Overall success beside the paper's and where the policy fails most."""
    per_seed = df.groupby("seed")["success"].mean().mul(100).round(2)
    total = 100 * float(df["success"].mean())
    maps = rows[(rows["plot"] != "mass") & (rows["episodes"] >= max(5, len(df) // (BINS * BINS * 4)))]
    worst = maps.nsmallest(5, "success_rate")
    lines = [f"# Performance (Fig. 4): {len(df)} episodes, seeds {', '.join(map(str, seeds))}", "",
             f"Success: **{total:.2f} %** (per seed: "
             + ", ".join(f"{s}: {v:.2f} %" for s, v in per_seed.items()) + f"); the paper: ~{PAPER_SUCCESS:.0f} %.", "",
             "Where it fails most (the 2-D bins with the lowest success):", ""]
    for r in worst.itertuples():
        lines.append(f"- {r.x} {r.x_lo:.3g}-{r.x_hi:.3g}, {r.y} {r.y_lo:.3g}-{r.y_hi:.3g}: "
                     f"{r.success_rate:.1f} % of {r.episodes}")
    lines += ["", "Success over mass:", "",
              markdown_table(rows[rows["plot"] == "mass"][["x_lo", "x_hi", "episodes", "success_rate"]].round(3))]
    return "\n".join(lines) + "\n"


def outputs(df: pd.DataFrame, cfg: EnvConfig, seeds: list[int]) -> tuple[pd.DataFrame, Figure, str, dict[str, Any]]:
    """(csv rows, figure, markdown, summary) of the study's episodes."""
    rows = tables(df, cfg)
    return rows, figure(rows, cfg), report(df, rows, seeds), {"success_rate": round(100 * df["success"].mean(), 2)}
