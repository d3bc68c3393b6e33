"""The sweep runner: a two-cell grid of the tiny config, resumed without redoing finished cells,
and the same grid as Ray tasks on a local instance."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest
import yaml

from np_throw.config import ConfigError
from np_throw.sweep import load_grid, main

GRID = {"config": "tiny", "seeds": [0], "overrides": ["train.total_frames=128"],
        "cells": {"base": [], "small_net": ["train.actor_hidden=[16]"]},
        "eval": {"num_configs": 4, "seed": 0, "overrides": []}, "resources": {"num_cpus": 1}}


def write_grid(tmp_path: Path, grid: dict) -> Path:
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump(grid))
    return path


def test_local_sweep_writes_tables_and_resumes(tmp_path):
    grid, out = write_grid(tmp_path, GRID), tmp_path / "sweep"
    summary = main(["--grid", str(grid), "--out", str(out), "--no-progress"])
    assert summary["cell"].tolist() == ["base", "small_net"] and (summary["seeds"] == 1).all()
    rows = pd.read_csv(out / "results.csv")
    assert rows["status"].tolist() == ["trained", "trained"] and (rows["frames"] == 128).all()
    assert rows["success_rate"].between(0, 1).all() and (rows["eval_configs"] == 4).all()
    # a killed sweep: one cell finished, the other lost its evaluation
    shutil.rmtree(out / "runs" / "small_net_s0" / "eval")
    main(["--grid", str(grid), "--out", str(out), "--no-progress"])
    rows = pd.read_csv(out / "results.csv")
    assert rows["status"].tolist() == ["kept", "resumed"]
    assert (out / "summary.md").read_text().count("|") > 10
    assert (out / "summary.png").stat().st_size > 10_000


def test_bad_grids_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="grid.cells: needs at least one cell"):
        load_grid(write_grid(tmp_path, {**GRID, "cells": {}}))
    with pytest.raises(ConfigError, match="grid.cells.base: seeds come from grid.seeds"):
        load_grid(write_grid(tmp_path, {**GRID, "cells": {"base": ["train.seed=3"]}}))
    with pytest.raises(ConfigError, match=r"grid: unknown keys \['colour'\]"):
        load_grid(write_grid(tmp_path, {**GRID, "colour": 1}))


def test_ray_sweep_gives_the_same_table(tmp_path):
    pytest.importorskip("ray")
    grid = write_grid(tmp_path, {**GRID, "cells": {"base": []}})
    main(["--grid", str(grid), "--out", str(tmp_path / "ray"), "--ray", "local"])
    rows = pd.read_csv(tmp_path / "ray" / "results.csv")
    assert rows[["cell", "seed", "status", "frames"]].values.tolist() == [["base", 0, "trained", 128]]


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "configs" / "sweeps").glob("*.yaml")),
                         ids=lambda p: p.stem)
def test_shipped_grids_make_valid_run_configs(path, monkeypatch):
    """Every cell of a shipped grid is a valid run config, and the checkpoints it starts from exist."""
    from np_throw.train_config import load_config

    monkeypatch.chdir(path.parents[2])  # grids name repository paths
    grid = load_grid(path)
    for name, ov in grid.cells.items():
        cfg = load_config(grid.config, [*grid.overrides, *ov])
        assert cfg.train.init_from is None or Path(cfg.train.init_from).is_file(), name
