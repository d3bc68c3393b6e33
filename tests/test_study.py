"""The simulation studies: their cells, tables and the command line on the shipped policy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.envs.config import OBJECT_FIELDS, load_env_config
from np_throw.study import __main__ as study_cli
from np_throw.study import generalization, sensitivity, uncertainty
from np_throw.study.cells import Cell, cell_table, model_overrides, summarize_cells

CHECKPOINT = Path(__file__).resolve().parents[1] / SHIPPED_POLICY


def test_sensitivity_cells_observe_one_field_only():
    base = load_env_config("cpu")
    t = cell_table(base, Cell("mu_k", observe="mu_k"), 200, seed=4)
    for f in OBJECT_FIELDS:
        if f != "mu_k":
            np.testing.assert_array_equal(t[f"{f}_obs"], t[f])
    lo, hi = base.object.mu_k
    assert t["mu_k_obs"].between(lo, hi).all() and (t["mu_k_obs"] != t["mu_k"]).mean() > 0.99
    assert abs(np.corrcoef(t["mu_k_obs"], t["mu_k"])[0, 1]) < 0.2  # drawn on its own
    with pytest.raises(ValueError, match="observe"):
        cell_table(base, Cell("x", observe="colour"), 4, seed=0)


def test_generalization_rows_are_valid_configs_in_table_ii_order():
    cells = generalization.cells()
    assert [c.name for c in cells[:2]] == ["Cuboids [Training]", "Cylinders"] and len(cells) == 24
    for c in cells:
        cfg = load_env_config(None, c.overrides)  # every row is a valid env config
        t = cell_table(cfg, c, 16, seed=0)
        if c.name in generalization.YCB:
            shape, w, h, m, _ = generalization.YCB[c.name]
            assert cfg.object.shape == shape and np.allclose(t[["width", "height", "mass"]], [w, h, m])
    assert model_overrides(cells[0]) == () and model_overrides(cells[-1]) == ()  # one env for both
    assert model_overrides(cells[1]) == ("env.object.shape=cylinder",)
    df = pd.DataFrame({"cell": ["Cylinders"] * 4 + ["Cuboids [Training]"] * 2, "success": [1, 1, 0, 1, 1, 0]})
    table = summarize_cells(df, cells[:2])
    assert table["success_rate"].tolist() == [50.0, 75.0] and table["difference"].tolist() == [-48.97, -23.54]


def test_sensitivity_ranking_finds_the_sensitive_field():
    """A synthetic policy that fails whenever mu_k is misjudged by more than 0.15 ranks mu_k first."""
    cfg = load_env_config("cpu")
    parts = []
    for c in sensitivity.cells():
        t = cell_table(cfg, c, 400, seed=1)
        t["cell"] = c.name
        t["success"] = (t["mu_k_obs"] - t["mu_k"]).abs() <= 0.15
        parts.append(t)
    loss = sensitivity.losses(pd.concat(parts, ignore_index=True), cfg)
    assert loss["field"].iloc[0] == "mu_k" and loss["loss"].iloc[0] > 50
    assert (loss["loss"].iloc[1:].abs() < 1e-9).all()
    assert "dynamic friction the most sensitive: yes" in sensitivity.report(loss)


@pytest.mark.parametrize("name,n,seeds,episodes", [("sensitivity", 4, "0", 20), ("performance", 6, "0,1", 12)])
def test_cli_writes_csv_png_md_json(tmp_path, name, n, seeds, episodes):
    summary = study_cli.main([name, "--checkpoint", str(CHECKPOINT), "--out", str(tmp_path), "--num-configs", str(n),
                              "--seeds", seeds, "--no-progress"])
    assert summary["episodes"] == episodes
    rows = pd.read_csv(tmp_path / f"{name}.csv")
    assert rows["episodes"].sum() == (episodes if name == "sensitivity" else 5 * episodes)  # mass line + 4 maps
    assert rows["success_rate"].between(0, 100).all()
    assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    assert "python -m np_throw.study" in (tmp_path / f"{name}.md").read_text()
    assert json.loads((tmp_path / f"{name}.json").read_text())["study"] == name


def test_uncertainty_cells_put_the_friction_error_within_nu():
    base = load_env_config("cpu")
    for c in uncertainty.cells()[:-1]:
        nu = float(c.name.removeprefix("nu_"))
        t = cell_table(load_env_config(base, c.overrides), c, 300, seed=2)
        assert model_overrides(c) == ()  # the estimates' noise shares one env with the others
        for f in OBJECT_FIELDS:
            err = (t[f"{f}_obs"] - t[f]).abs()
            assert err.max() <= (nu if f in uncertainty.FRICTION else 0.0) + 1e-12
            if f in uncertainty.FRICTION and nu > 0:
                assert err.max() > 0.8 * nu
    assert uncertainty.cells()[-1].observe == "mu_k"


def test_uncertainty_report_reads_a_sensitive_and_a_robust_policy():
    """Synthetic: a policy that fails once mu_k is misjudged by more than 0.1 drops, one that always
    succeeds does not; the sensitivity rows fall off the zero error for the first only."""
    cfg = load_env_config("cpu")
    parts = []
    for c in uncertainty.cells():
        t = cell_table(load_env_config(cfg, c.overrides), c, 400, seed=1)
        for policy, ok in (("exact", (t["mu_k_obs"] - t["mu_k"]).abs() <= 0.1), ("+-0.3", True)):
            parts.append(t.assign(cell=c.name, policy=policy, success=ok))
    rows, _, text, summary = uncertainty.outputs(pd.concat(parts, ignore_index=True), cfg, [1])
    drops = {d["policy"]: d for d in summary["policies"]}
    assert drops["exact"]["at_0"] == 100.0 and drops["exact"]["drop"] > 60 and drops["+-0.3"]["drop"] == 0.0
    sens = rows[(rows["kind"] == "mu_k_estimate") & (rows["policy"] == "exact")]
    far = sens[(sens["error_hi"] <= -0.2) | (sens["error_lo"] >= 0.2)]
    assert (far["success_rate"] == 0).all() and sens["success_rate"].max() > 0
    assert "trained exact: 100.0 % at no error" in text


def test_uncertainty_cli_compares_checkpoints_by_their_training_noise(tmp_path):
    import torch

    ck = torch.load(CHECKPOINT, weights_only=False)
    ck["config"]["env"]["object"]["estimate_noise"] = {"mu_s": 0.3, "mu_k": 0.3}
    noisy = tmp_path / "noisy.pt"
    torch.save(ck, noisy)
    summary = study_cli.main(["uncertainty", "--checkpoint", str(CHECKPOINT), "--checkpoint", str(noisy),
                              "--out", str(tmp_path / "out"), "--num-configs", "3", "--no-progress"])
    assert summary["episodes"] == 2 * len(uncertainty.cells()) * 3
    assert [d["policy"] for d in summary["policies"]] == ["exact", "+-0.3"]
    assert (tmp_path / "out" / "uncertainty.png").stat().st_size > 10_000
    rows = pd.read_csv(tmp_path / "out" / "uncertainty.csv")  # the names survive a CSV round trip
    assert set(rows["policy"]) == {"exact", "+-0.3"}
    with pytest.raises(SystemExit):
        study_cli.main(["sensitivity", "--checkpoint", str(CHECKPOINT), "--checkpoint", str(noisy),
                        "--out", str(tmp_path / "bad")])
