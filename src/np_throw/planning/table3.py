"""The paper's real-world evaluation (Table III) in simulation: ``python -m np_throw.evaluate --table3 --out DIR``.

The five objects of :data:`np_throw.planning.objects.PRESETS` at the paper's twelve targets
(200/250/300/350 cm x 15/105/185 cm), ``plan.candidates`` (64) random level-tray initial
configurations each, planned as ``python -m np_throw.plan`` does (same safety gate). Per
cell: the share of the 64 that the simulation predicts to succeed, the share that also pass
the gate (what could be run on the robot), and over those the mean (std) max end-effector
speed and throw time. A cell with none that passes is infeasible; the limit named is the one
that refused most of its successful candidates ("no success" when none succeeded). Printed
beside the paper's numbers, saved as ``DIR/table3.csv`` and ``DIR/table3.md``.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from np_throw.planning.config import PlanConfig
from np_throw.planning.geometry import ThrowGeometry
from np_throw.planning.objects import PRESETS
from np_throw.planning.plan import assess, policy_overrides, simulate
from np_throw.rollout import Policy

OBJECTS = ("tissue_box", "wood_block", "chips_can", "bottle", "large_box")  # the paper's #1..#5
TARGETS = [(r, z) for r in (2.0, 2.5, 3.0, 3.5) for z in (0.15, 1.05, 1.85)]  # m
# Table III of the paper: real successes out of 10 per object (None: F, failed), max EE speed
# (m/s) and throw time (ms) as mean, std per target.
PAPER = {
    (2.0, 0.15): ([10, 10, 10, 10, 10], (3.45, 0.02), (614, 39)),
    (2.0, 1.05): ([10, 10, 10, 10, 10], (3.87, 0.07), (701, 49)),
    (2.0, 1.85): ([10, 10, 10, 10, 10], (4.53, 0.05), (1141, 50)),
    (2.5, 0.15): ([10, 9, 9, 10, 10], (4.05, 0.09), (745, 68)),
    (2.5, 1.05): ([10, 10, 10, 10, 10], (4.07, 0.06), (1005, 57)),
    (2.5, 1.85): ([10, 10, 10, 9, 10], (4.70, 0.04), (1263, 63)),
    (3.0, 0.15): ([10, 8, 9, 10, 10], (4.10, 0.07), (1112, 64)),
    (3.0, 1.05): ([10, 10, 10, 9, 8], (4.39, 0.02), (1178, 44)),
    (3.0, 1.85): ([10, 10, None, None, None], (4.97, 0.04), (1390, 59)),
    (3.5, 0.15): ([9, 10, 10, 9, 10], (4.42, 0.04), (1265, 51)),
    (3.5, 1.05): ([10, 8, None, None, None], (4.62, 0.02), (1226, 48)),
    (3.5, 1.85): ([None, None, None, None, None], (5.18, 0.04), (1455, 50)),
}


def _cell(cands: list[Any], plan: PlanConfig) -> dict[str, Any]:
    """Statistics of one object x target cell."""
    n = len(cands)
    succ = [c for c in cands if c.success]
    ok = [c for c in succ if c.safe]
    ee = np.array([c.predicted(plan)["max_ee_speed_m_s"] for c in ok])
    tt = np.array([c.throw_time(plan.motion_threshold) for c in ok]) * 1e3
    reasons = Counter(lim for c in succ for lim in {v.limit for v in c.violations})
    limit = "" if ok else (reasons.most_common(1)[0][0] if reasons else "no success")
    return {
        "configs": n, "sim_success": len(succ) / n, "success": len(ok) / n, "feasible": bool(ok),
        "limit": limit, "refusals": "; ".join(f"{k} {v}" for k, v in sorted(reasons.items())),
        "mean_max_ee_speed": float(ee.mean()) if len(ee) else math.nan,
        "std_max_ee_speed": float(ee.std()) if len(ee) else math.nan,
        "mean_throw_time_ms": float(tt.mean()) if len(tt) else math.nan,
        "std_throw_time_ms": float(tt.std()) if len(tt) else math.nan,
    }


def run_table3(checkpoint: str | Path, plan: PlanConfig | None = None, overrides: list[str] | None = None,
               progress: bool = True) -> pd.DataFrame:
    """One row per object x target (see the module docstring)."""
    plan = (plan or PlanConfig()).validate()
    rows = []
    k = plan.candidates
    targets = np.repeat(np.array(TARGETS), k, axis=0)
    bar = tqdm(total=len(OBJECTS) * len(targets), unit="throws", disable=not progress)
    for oi, name in enumerate(OBJECTS):
        obj = PRESETS[name]
        policy = Policy(checkpoint, policy_overrides(plan, obj, overrides))
        plan = plan.for_wrist(policy.cfg.env.robot.wrist)  # as plan_throw: the joint map of the policy's model
        n = len(targets)
        cands = simulate(policy, targets, np.tile(obj.true_row(), (n, 1)), np.tile(obj.observed_row(), (n, 1)),
                         None, plan, plan.seed + oi)
        geom = ThrowGeometry(policy.cfg.env, plan.clearance_pairs)
        for c in cands:
            if c.success:  # unsuccessful ones are refused anyway; their reasons are not needed
                assess(c, geom, plan)
        for ti, (r, z) in enumerate(TARGETS):
            cell = _cell(cands[ti * k:(ti + 1) * k], plan)
            paper = PAPER[(r, z)]
            rows.append({"object": name, "object_no": oi + 1, "r_cm": round(r * 100), "z_cm": round(z * 100), **cell,
                         "paper_success_of_10": paper[0][oi], "paper_max_ee_speed": paper[1][0],
                         "paper_max_ee_speed_std": paper[1][1], "paper_throw_time_ms": paper[2][0],
                         "paper_throw_time_ms_std": paper[2][1]})
        bar.update(n)
    bar.close()
    return pd.DataFrame(rows)


def _pct(v: float) -> str:
    return f"{100 * v:.0f}"


def markdown(df: pd.DataFrame) -> str:
    """The side-by-side table: per target and object, our success % (paper: /10), then the
    target's mean max EE speed and throw time, ours over all objects' passing throws vs the paper's."""
    head = ["r [cm]", "z [cm]"] + [f"#{i + 1} {n}" for i, n in enumerate(OBJECTS)] + [
        "M.EE.V. [m/s] sim", "paper", "Throw T. [ms] sim", "paper"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (r, z), g in df.groupby(["r_cm", "z_cm"], sort=True):
        cells = []
        for name in OBJECTS:
            row = g[g["object"] == name].iloc[0]
            ours = _pct(row["success"]) + " %" if row["feasible"] else f"F ({row['limit']})"
            paper = row["paper_success_of_10"]
            paper_s = "F" if paper is None or (isinstance(paper, float) and math.isnan(paper)) else f"{int(paper)}/10"
            cells.append(f"{ours} [{_pct(row['sim_success'])} %] / {paper_s}")
        ok = g[g["feasible"]]
        w = ok["success"] * ok["configs"]
        ee = (ok["mean_max_ee_speed"] * w).sum() / w.sum() if len(ok) else math.nan
        tt = (ok["mean_throw_time_ms"] * w).sum() / w.sum() if len(ok) else math.nan
        p = g.iloc[0]
        lines.append("| " + " | ".join([str(r), str(z), *cells,
                                         "-" if math.isnan(ee) else f"{ee:.2f}",
                                         f"{p['paper_max_ee_speed']:.2f}+-{p['paper_max_ee_speed_std']:.2f}",
                                         "-" if math.isnan(tt) else f"{tt:.0f}",
                                         f"{p['paper_throw_time_ms']:.0f}+-{p['paper_throw_time_ms_std']:.0f}"]) + " |")
    return "\n".join(lines)


def table3(checkpoint: str | Path, out: str | Path | None = None, plan: PlanConfig | None = None,
           overrides: list[str] | None = None, progress: bool = True) -> tuple[pd.DataFrame, str]:
    """Run Table III; write ``table3.csv`` and ``table3.md`` under ``out`` when given."""
    t0 = time.time()
    df = run_table3(checkpoint, plan, overrides, progress)
    md = markdown(df)
    note = (f"\n\nPer object: success % = predicted to succeed and passing the safety gate, out of "
            f"{int(df['configs'].iloc[0])} initial configurations; [sim %] = predicted to succeed; "
            f"F (limit) = none passes, with the limit that refused most of the successful ones; "
            f"/ paper's real successes out of 10. {time.time() - t0:.0f} s.")
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        df.to_csv(out / "table3.csv", index=False)
        (out / "table3.md").write_text(md + note + "\n")
    return df, md + note
