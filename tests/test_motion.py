"""Arm motion around the throw (np_throw.motion): settle time and RMS jerk on known streams,
and evaluate reports them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.motion import arm_motion

DT = 0.05


def stream(speeds: list[float], jerk: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    qd = np.zeros((1, len(speeds), 3))
    qd[0, :, 1] = speeds
    return qd, np.full_like(qd, jerk)


def test_settle_time_is_from_the_release_to_the_first_step_at_rest_for_good() -> None:
    # moving until the 6th step end (0.30 s), a dip below the threshold at 0.15 s does not count
    qd, jerk = stream([0.5, 0.4, 0.01, 0.3, 0.2, 0.1, 0.0, 0.0, 0.0, 0.0])
    m = arm_motion(qd, jerk, DT, np.array([0.1]), np.array([True]), rest_speed=0.05)
    assert m["settled"][0] and m["settle_time_s"][0] == pytest.approx(0.35 - 0.1)
    moving, _ = stream([0.5] * 10)  # still moving at the end: not settled, the rest of the horizon
    m = arm_motion(moving, jerk, DT, np.array([0.1]), np.array([True]), rest_speed=0.05)
    assert not m["settled"][0] and m["settle_time_s"][0] == pytest.approx(0.5 - 0.1)
    m = arm_motion(qd, jerk, DT, np.array([0.0]), np.array([False]), rest_speed=0.05)
    assert np.isnan(m["settle_time_s"][0]) and not m["settled"][0]


def test_rms_jerk_before_and_after_the_release() -> None:
    qd, jerk = stream([0.0] * 20)
    jerk[0, :4] = 100.0  # up to the release at 0.2 s, every joint
    jerk[0, 10:, 0] = 30.0  # from 0.5 s (= release + 0.3 s), one joint of three
    m = arm_motion(qd, jerk, DT, np.array([0.2]), np.array([True]), rest_speed=0.05)
    assert m["rms_jerk_before_release"][0] == pytest.approx(100.0)
    assert m["rms_jerk_after_release"][0] == pytest.approx(30.0 / np.sqrt(3))


def test_evaluate_reports_the_motion(tmp_path: Path) -> None:
    from np_throw.evaluate import evaluate

    ck = Path(__file__).resolve().parents[1] / SHIPPED_POLICY
    s = evaluate(ck, num_configs=16, seed=1, out=tmp_path, progress=False)
    assert s["sim_timestep_s"] == 0.001  # trained at 500 Hz, evaluated at its run's train.eval_timestep
    assert evaluate(ck, num_configs=2, seed=1, progress=False, overrides=["env.sim.timestep=0.002"])["sim_timestep_s"] \
        == 0.002  # unless the command line names one
    assert 0 < s["median_settle_time_s"] <= s["p95_settle_time_s"] < 3.2
    assert s["median_rms_jerk_before_release"] > 0 and 0 <= s["settled_rate"] <= 1
    import pandas as pd

    df = pd.read_csv(tmp_path / "episodes.csv")
    assert {"settle_time_s", "settled", "rms_jerk_after_release", "rms_jerk_before_release"} <= set(df.columns)
