"""The transfer study (np_throw.study.transfer) with a hidden effect of known size: a plan's stream
replayed open loop lands where the plan predicted on its own model, a null model changes nothing,
and viscous joint friction moves the nominal throw's landing, more friction further."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.config import to_dict
from np_throw.planning.config import PlanConfig
from np_throw.planning.objects import parse_object
from np_throw.planning.plan import plan_throw
from np_throw.rollout import Policy
from np_throw.study import __main__ as study_cli
from np_throw.study import transfer

CHECKPOINT = Path(__file__).resolve().parents[1] / SHIPPED_POLICY
TARGET = (2.5, 0.15)


def model_yaml(d: Path, viscous: float | None) -> Path:
    """A model.yaml as ``sysid diagnose`` writes it: the policy's env with (or without) viscous
    joint friction of ``viscous`` N m s/rad on the three planar joints."""
    env = to_dict(Policy(CHECKPOINT).cfg.env)
    env["robot"]["effects"] = [] if viscous is None else [
        {"name": "viscous_friction", "params": {"viscous": [viscous] * 3}}]
    path = d / f"model_{viscous}.yaml"
    path.write_text(yaml.safe_dump({"env": env}))
    return path


@pytest.fixture(scope="module")
def nominal_plan():
    return plan_throw(CHECKPOINT, TARGET, parse_object("wood_block"), None, PlanConfig(candidates=8))


def planned(plan) -> list[transfer.PlannedThrow]:
    """Every candidate of ``plan`` as a planned stream."""
    return [transfer.PlannedThrow("policy", "nominal", True, c.q0, c.trajectory.time, c.trajectory.q, c.trajectory.qd,
                                  float(c.outcome["cross_x"]), c.obj, plan.plan_cfg) for c in plan.candidates]


def test_a_plans_streams_replayed_open_loop_land_where_the_plan_predicted(nominal_plan) -> None:
    throws = [t for t, c in zip(planned(nominal_plan), nominal_plan.candidates, strict=True) if c.outcome["crossed"]]
    x = transfer.replay(nominal_plan.env_cfg, throws, TARGET[1])
    diff = np.abs(x - np.array([t.predicted_x for t in throws]))
    # the env commands in float32, the stream is float64 (~1e-7 rad apart): on some throws that flips
    # a contact at the release and the landing moves 1-2 cm (rounding the stream itself to float32
    # moves 3 of these 8 by 0.6-2 cm). A replay that is off (a late command, another interpolation)
    # moves every throw; one that is right lands the unflipped ones within a millimetre.
    assert len(throws) >= 4 and (diff < 1e-3).sum() >= max(2, len(throws) // 4) and diff.max() < 0.02, diff


def test_viscous_friction_of_known_size_moves_the_nominal_throw(tmp_path: Path, nominal_plan) -> None:
    best = planned(nominal_plan)[nominal_plan.best.index]
    landing = {}
    for viscous in (None, 10.0, 40.0):
        ov = transfer.identified_overrides(model_yaml(tmp_path, viscous))
        cfg = Policy(CHECKPOINT, ["env.object.shape=box", *ov]).cfg.env
        landing[viscous] = float(transfer.replay(cfg, [best], TARGET[1])[0])
    nominal = float(transfer.replay(nominal_plan.env_cfg, [best], TARGET[1])[0])
    assert landing[None] == pytest.approx(nominal, abs=1e-6)  # the null model is the nominal one
    shift = {v: abs(landing[v] - landing[None]) for v in (10.0, 40.0)}
    assert 0.002 < shift[10.0] < shift[40.0]  # the arm lags its command more: the throw changes, more friction more


def test_a_model_without_a_robot_section_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "model.yaml"
    path.write_text(yaml.safe_dump({"sysid": {"seed": 0}}))
    with pytest.raises(ValueError, match="no env.robot section"):
        transfer.identified_overrides(path)


def test_cli_writes_csv_md_png_json_and_a_null_model_costs_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    summary = study_cli.main(["transfer", "--checkpoint", str(CHECKPOINT), "--model", str(model_yaml(tmp_path, None)),
                              "--out", str(out), "--num-configs", "16", "--no-progress"])
    assert sorted(p.name for p in out.iterdir()) == ["transfer.csv", "transfer.json", "transfer.md", "transfer.png"]
    assert summary["success_cost_points"] == 0 and summary["nominal_plan_landing_shift_m"] == pytest.approx(0, abs=1e-6)
    assert summary["nominal_plan_candidates"]["max_abs_shift_m"] == pytest.approx(0, abs=1e-6)
    assert json.loads((out / "transfer.json").read_text())["study"] == "transfer"
    with pytest.raises(SystemExit):
        study_cli.main(["performance", "--checkpoint", str(CHECKPOINT), "--out", str(out),
                        "--model", str(tmp_path / "m.yaml")])
