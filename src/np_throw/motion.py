"""What the commanded arm does around the throw: how long it takes to come to rest after the
release, and how hard it jerks before and after it.

Measured on the commanded stream at the policy steps' ends (20 Hz): ``qd`` [N, T, J] the
commanded joint velocities and ``jerk`` [N, T, J] the commanded jerk held over each step.

- settle time: from the release until every joint's commanded |qd| stays below ``rest_speed``
  (the first step end after the last one at or above it); an episode still moving at the last
  step has not settled (``settled`` false, its settle time the rest of the horizon, a lower bound);
- RMS jerk after the release: over the joints and the steps that begin ``quiet_delay`` s or
  more after the release (the braking right after the release is left out);
- RMS jerk before the release: over the joints and the steps up to the release.

An episode without a release has none of these (NaN).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

QUIET_DELAY_S = 0.3  # s after the release before the post-release jerk counts


def arm_motion(qd: np.ndarray, jerk: np.ndarray, dt: float, release_time: np.ndarray, released: np.ndarray,
               rest_speed: float, quiet_delay: float = QUIET_DELAY_S) -> dict[str, np.ndarray]:
    """Per episode: ``settle_time_s``, ``settled``, ``rms_jerk_after_release`` and
    ``rms_jerk_before_release`` (see the module docstring); ``dt`` is the policy step (s)."""
    n, steps, _ = qd.shape
    end = (np.arange(steps) + 1) * dt  # [T] time at each step's end
    start = end - dt
    moving = np.abs(qd).max(-1) >= rest_speed  # [N, T]
    after = end[None, :] > release_time[:, None]
    last = np.where(moving & after, end[None, :], -np.inf).max(-1)  # last moving step end after the release
    settled = ~(moving[:, -1] & after[:, -1])
    quiet_from = np.where(np.isfinite(last), last + dt, release_time)  # the first step end at rest
    settle = np.where(settled, np.maximum(quiet_from - release_time, 0.0), end[-1] - release_time)

    def rms(mask: np.ndarray) -> np.ndarray:
        count = mask.sum(-1) * jerk.shape[-1]
        total = ((jerk**2).sum(-1) * mask).sum(-1)
        return np.where(count > 0, np.sqrt(total / np.maximum(count, 1)), np.nan)

    rel = released.astype(bool)
    nan = np.full(n, np.nan)
    return {
        "settle_time_s": np.where(rel, settle, nan),
        "settled": rel & settled,
        "rms_jerk_after_release": np.where(rel, rms(start[None, :] >= release_time[:, None] + quiet_delay), nan),
        "rms_jerk_before_release": np.where(rel, rms(end[None, :] <= release_time[:, None] + 1e-9), nan),
    }


def motion_summary(df: pd.DataFrame) -> dict[str, float]:
    """Median and 95th percentile of the settle time, the share settled and the median RMS jerks
    over the released episodes of an ``episodes.csv`` table (empty when none was released or the
table has no motion columns)."""
    rel = df[df["released"]]
    if not len(rel) or "settle_time_s" not in rel:
        return {}
    settle = rel["settle_time_s"].to_numpy(dtype=float)
    return {
        "median_settle_time_s": float(np.median(settle)),
        "p95_settle_time_s": float(np.percentile(settle, 95)),
        "settled_rate": float(rel["settled"].mean()),
        "median_rms_jerk_after_release": float(rel["rms_jerk_after_release"].median()),
        "median_rms_jerk_before_release": float(rel["rms_jerk_before_release"].median()),
    }
