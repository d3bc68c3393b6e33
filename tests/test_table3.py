"""Table III in simulation: the grid, the paper's numbers, the files (one start per cell)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.planning.config import PlanConfig
from np_throw.planning.table3 import OBJECTS, PAPER, TARGETS, table3

CHECKPOINT = Path(__file__).resolve().parents[1] / SHIPPED_POLICY


def test_table3_small(tmp_path):
    df, md = table3(CHECKPOINT, tmp_path, PlanConfig(candidates=1), progress=False)
    assert len(df) == len(OBJECTS) * len(TARGETS) == 60
    assert set(df["object"]) == set(OBJECTS)
    assert ((df["success"] <= df["sim_success"]) & (df["sim_success"] <= 1)).all()
    infeasible = df[~df["feasible"]]
    assert (infeasible["limit"] != "").all() and (df[df["feasible"]]["limit"] == "").all()
    row = df[(df["r_cm"] == 350) & (df["z_cm"] == 185)].iloc[0]
    assert row["paper_max_ee_speed"] == PAPER[(3.5, 1.85)][1][0] == 5.18
    saved = pd.read_csv(tmp_path / "table3.csv")
    assert len(saved) == 60 and "paper_throw_time_ms" in saved.columns
    text = (tmp_path / "table3.md").read_text()
    assert text.count("\n| ") == len(TARGETS) and "5.18+-0.04" in text and "1455+-50" in text
    assert md.splitlines()[0] == text.splitlines()[0]
