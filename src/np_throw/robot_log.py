"""The project's named-column CSV layouts for robot command streams and measured robot data.

``TRAJECTORY_COLUMNS`` is the exported command trajectory (``plan --out``): ``time`` then
``q_0..q_5`` and ``qd_0..qd_5``. ``ROBOT_LOG_COLUMNS`` is a measured run (``deploy`` writes it,
``sysid`` reads it): ``time`` then the commanded and the measured joint positions and
velocities. Joints are in UR order (``UR_JOINTS``); units are s, rad, rad/s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

UR_JOINTS = ("base", "shoulder", "elbow", "wrist_1", "wrist_2", "wrist_3")
N_UR = len(UR_JOINTS)


def _cols(prefix: str) -> list[str]:
    return [f"{prefix}_{i}" for i in range(N_UR)]


TRAJECTORY_COLUMNS = ["time", *_cols("q"), *_cols("qd")]
ROBOT_LOG_COLUMNS = ["time", *_cols("q_cmd"), *_cols("qd_cmd"), *_cols("q_meas"), *_cols("qd_meas")]


def _block(name: str, a: np.ndarray, n: int) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (n, N_UR):
        raise ValueError(f"{name}: expected shape ({n}, {N_UR}), got {a.shape}")
    return a


def write_robot_log(path: str | Path, time: np.ndarray, q_cmd: np.ndarray, qd_cmd: np.ndarray,
                    q_meas: np.ndarray, qd_meas: np.ndarray) -> Path:
    """Write a measured run: ``time`` [T] (s) and four [T, 6] arrays (rad, rad/s, UR order)."""
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    n = len(t)
    data = np.concatenate([t[:, None], _block("q_cmd", q_cmd, n), _block("qd_cmd", qd_cmd, n),
                           _block("q_meas", q_meas, n), _block("qd_meas", qd_meas, n)], axis=1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(data, columns=ROBOT_LOG_COLUMNS).to_csv(path, index=False)
    return path


def read_robot_log(path: str | Path) -> pd.DataFrame:
    """A measured run as written by :func:`write_robot_log`; a clear error for missing columns."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"robot log not found: {path}")
    df = pd.read_csv(path)
    missing = [c for c in ROBOT_LOG_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing columns {missing}")
    return df
