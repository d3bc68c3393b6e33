"""Study cells: a set of configurations (a config's sampling ranges, a model change, an
observation error) evaluated on a policy, batched, and summarized per cell."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from np_throw.envs.config import OBJECT_FIELDS, EnvConfig, load_env_config
from np_throw.envs.sampling import SAMPLING_RANGES
from np_throw.rollout import Policy, config_init, run_episodes, sample_table


@dataclass
class Cell:
    """One row of a study: configurations drawn from the policy's env config with
    ``overrides`` (``env.*``: sampling ranges, ``object.shape``, ...)."""

    name: str
    overrides: list[str] = field(default_factory=list)
    paper: float | None = None  # the paper's success rate (%) for this row, where it gives one
    group: str = ""  # the table section it belongs to
    observe: str | None = None  # an object field whose estimate is drawn on its own from the
    # base config's range while every other estimate is exact (the sensitivity study)


def cell_table(base: EnvConfig, cell: Cell, n: int, seed: int) -> pd.DataFrame:
    """The ``n`` configurations of ``cell`` for ``seed`` (``CONFIG_COLUMNS`` + ``OBS_COLUMNS``)."""
    cfg = load_env_config(base, cell.overrides)
    table = sample_table(cfg, n, seed)
    if cell.observe is not None:
        if cell.observe not in OBJECT_FIELDS:
            raise ValueError(f"observe: expected one of {OBJECT_FIELDS}, got {cell.observe!r}")
        gen = torch.Generator().manual_seed(int(seed) + 7919)
        lo, hi = getattr(base.object, cell.observe)
        for f in OBJECT_FIELDS:
            table[f"{f}_obs"] = table[f]
        table[f"{cell.observe}_obs"] = (lo + (hi - lo) * torch.rand(n, generator=gen, dtype=torch.float64)).numpy()
    return table


def model_overrides(cell: Cell) -> tuple[str, ...]:
    """The overrides of ``cell`` that change the simulated model, not only the sampling ranges or
    the estimates' noise: cells that share them run in one batched env."""
    keys = [o.split("=", 1)[0].strip().removeprefix("env.") for o in cell.overrides]
    return tuple(o for o, k in zip(cell.overrides, keys, strict=True)
                 if k not in SAMPLING_RANGES and not k.startswith("object.estimate_noise"))


def run_cells(checkpoint: str | Path, cells: list[Cell], num_configs: int, seeds: list[int], batch: int = 2048,
              overrides: list[str] | None = None, progress: bool = True) -> pd.DataFrame:
    """One deterministic episode per configuration of every cell and seed: ``run_episodes``'
    rows with ``cell`` and ``seed`` columns. Cells that differ only in their sampling ranges
    share batched envs of up to ``batch`` simulations."""
    if num_configs < 1 or batch < 1 or not seeds:
        raise ValueError(f"need --num-configs >= 1, --batch >= 1 and a seed, got {num_configs}, {batch}, {seeds}")
    groups: dict[tuple[str, ...], list[Cell]] = {}
    for cell in cells:
        groups.setdefault(model_overrides(cell), []).append(cell)
    frames = []
    bar = tqdm(total=len(cells) * len(seeds) * num_configs, unit="episodes", disable=not progress)
    for model, members in groups.items():
        pol = Policy(checkpoint, [*(overrides or []), *model])
        parts = []
        for cell in members:
            for seed in seeds:
                t = cell_table(pol.cfg.env, cell, num_configs, seed)
                t.insert(0, "seed", seed)
                t.insert(0, "cell", cell.name)
                parts.append(t)
        table = pd.concat(parts, ignore_index=True)
        for i in range(0, len(table), batch):
            chunk = table.iloc[i:i + batch]
            env, actor = pol.make_env(len(chunk), seeds[0])
            df = run_episodes(env, actor, config_init(chunk))
            df.insert(0, "seed", chunk["seed"].to_numpy())
            df.insert(0, "cell", chunk["cell"].to_numpy())
            frames.append(df)
            bar.update(len(chunk))
    bar.close()
    return pd.concat(frames, ignore_index=True)


def summarize_cells(df: pd.DataFrame, cells: list[Cell]) -> pd.DataFrame:
    """One row per cell: group, episodes, success rate (%), the paper's, and the difference."""
    rows = []
    for c in cells:
        d = df[df["cell"] == c.name]
        ours = 100.0 * float(d["success"].mean()) if len(d) else math.nan
        rows.append({"group": c.group, "cell": c.name, "overrides": " ".join(c.overrides), "episodes": len(d),
                     "success_rate": round(ours, 2), "paper": c.paper,
                     "difference": None if c.paper is None else round(ours - c.paper, 2)})
    return pd.DataFrame(rows)


def binned(df: pd.DataFrame, x: str, edges_x: np.ndarray, y: str | None = None,
           edges_y: np.ndarray | None = None) -> pd.DataFrame:
    """Success per bin of ``x`` (and ``y``): rows x_lo, x_hi[, y_lo, y_hi], episodes, success_rate (%)."""
    ix = np.clip(np.digitize(df[x], edges_x) - 1, 0, len(edges_x) - 2)
    keys = {"ix": ix}
    if y is not None:
        keys["iy"] = np.clip(np.digitize(df[y], edges_y) - 1, 0, len(edges_y) - 2)
    g = pd.DataFrame({**keys, "success": df["success"].to_numpy()}).groupby(list(keys))["success"]
    out = g.agg(["size", "mean"]).reset_index()
    rows = pd.DataFrame({"x_lo": edges_x[out["ix"]], "x_hi": edges_x[out["ix"] + 1]})
    if y is not None:
        rows["y_lo"], rows["y_hi"] = edges_y[out["iy"]], edges_y[out["iy"] + 1]
    rows["episodes"] = out["size"].to_numpy()
    rows["success_rate"] = (100.0 * out["mean"]).round(2).to_numpy()
    return rows


def markdown_table(df: pd.DataFrame) -> str:
    """``df`` as a GitHub markdown table (no tabulate dependency)."""
    head = "| " + " | ".join(str(c) for c in df.columns) + " |"
    sep = "|" + "---|" * len(df.columns)
    body = ["| " + " | ".join("" if (isinstance(v, float) and math.isnan(v)) or v is None else str(v) for v in row)
            + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, sep, *body])
