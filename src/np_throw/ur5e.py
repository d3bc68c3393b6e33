"""The real UR5e's side of the project: its joints, the map between them and the planar model's,
the command trajectory type and the named-column CSV layouts for command streams and measured
robot data, which planning, deployment and system identification share.

``TRAJECTORY_COLUMNS`` is the exported command trajectory (``plan --out``): ``time`` then
``q_0..q_5`` and ``qd_0..qd_5``. ``ROBOT_LOG_COLUMNS`` is a measured run (``deploy`` writes it,
``sysid`` reads it): ``time`` then the commanded and the measured joint positions and
velocities. Joints are in UR order (``UR_JOINTS``); units are s, rad, rad/s. The planar joints
(shoulder_lift, elbow, wrist_1) are UR joints 1-3, at ``ur_offset`` from the model's angles;
base pan, wrist_2 and wrist_3 are held at ``ur_held`` (both fields of ``PlanConfig``; unset, the
map of the model's wrist, ``WRIST_MAPS``).
"""

from __future__ import annotations

import hashlib
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import pandas as pd

from np_throw.tables import read_csv, read_table

UR_JOINTS = ("base", "shoulder", "elbow", "wrist_1", "wrist_2", "wrist_3")
N_UR = len(UR_JOINTS)


def _cols(prefix: str) -> list[str]:
    return [f"{prefix}_{i}" for i in range(N_UR)]


TRAJECTORY_FILES = ("trajectory.csv", "trajectory.npz")  # what plan --out exports
SUMMARY_FILE = "summary.json"  # beside them: the gate's verdict and their sha256
TRAJECTORY_COLUMNS = ["time", *_cols("q"), *_cols("qd")]
ROBOT_LOG_COLUMNS = ["time", *_cols("q_cmd"), *_cols("qd_cmd"), *_cols("q_meas"), *_cols("qd_meas")]



UR_PLANAR = (1, 2, 3)  # UR indices of shoulder_lift, elbow, wrist_1
UR_HELD = (0, 4, 5)  # base pan, wrist_2, wrist_3
# env.robot.wrist -> (ur_offset, ur_held): UR angles of the planar model's (docs/planning.md)
WRIST_MAPS = {"paper": ((0.0, 0.0, 0.0), (0.0, math.pi / 2, 0.0)),
              "flipped": ((0.0, 0.0, math.pi), (0.0, -math.pi / 2, math.pi))}


class JointMap(Protocol):
    """The sim -> UR joint map (``PlanConfig`` has it)."""

    ur_offset: list[float] | None  # rad, UR angle - sim angle for shoulder_lift, elbow, wrist_1
    ur_held: list[float] | None  # rad, base pan, wrist_2, wrist_3 (None: the paper wrist's)


def joint_map(plan: JointMap) -> tuple[np.ndarray, np.ndarray]:
    """(ur_offset [3], ur_held [3]) of ``plan``; an unset one is the default (paper) wrist's."""
    offset, held = WRIST_MAPS["paper"]
    return (np.asarray(offset if plan.ur_offset is None else plan.ur_offset, dtype=np.float64),
            np.asarray(held if plan.ur_held is None else plan.ur_held, dtype=np.float64))


@dataclass
class Trajectory:
    """A joint command stream in UR order: time [T] (s), q, qd, qdd, jerk [T, 6]."""

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    jerk: np.ndarray
    derived: bool = False  # qdd and jerk are finite differences of qd (read from a CSV)

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return float(self.time[1] - self.time[0])

    @property
    def rate(self) -> float:
        """Samples per second."""
        return 1.0 / self.dt

    def __len__(self) -> int:
        return len(self.time)


def planar_to_ur(q: np.ndarray, plan: JointMap) -> np.ndarray:
    """UR joint angles [..., 6] from planar angles [..., 3] (held joints at ``plan.ur_held``)."""
    q = np.asarray(q, dtype=np.float64)
    out = np.zeros((*q.shape[:-1], N_UR))
    offset, held = joint_map(plan)
    out[..., list(UR_PLANAR)] = q + offset
    out[..., list(UR_HELD)] = held
    return out


def ur_to_planar(q_ur: np.ndarray, plan: JointMap) -> np.ndarray:
    """Planar angles [..., 3] from UR joint angles [..., 6]."""
    return np.asarray(q_ur, dtype=np.float64)[..., list(UR_PLANAR)] - joint_map(plan)[0]


def rates_to_ur(x: np.ndarray) -> np.ndarray:
    """Joint rates [..., 3] -> [..., 6] (held joints at rest)."""
    out = np.zeros((*x.shape[:-1], N_UR))
    out[..., list(UR_PLANAR)] = x
    return out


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
    df = read_csv(path, "robot log")
    missing = [c for c in ROBOT_LOG_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing columns {missing}")
    return df


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_trajectory(traj: Trajectory, out: str | Path) -> tuple[Path, Path]:
    """Write ``out/trajectory.csv`` (TRAJECTORY_COLUMNS) and ``out/trajectory.npz`` (the same
    columns as arrays, plus qdd and jerk [T, 6])."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = np.concatenate([traj.time[:, None], traj.q, traj.qd], axis=1)
    csv = out / "trajectory.csv"
    pd.DataFrame(data, columns=TRAJECTORY_COLUMNS).to_csv(csv, index=False, float_format="%.10g")
    npz = out / "trajectory.npz"
    np.savez(npz, columns=np.array(TRAJECTORY_COLUMNS), data=data, time=traj.time, q=traj.q, qd=traj.qd,
             qdd=traj.qdd, jerk=traj.jerk)
    return csv, npz


def read_trajectory(path: str | Path) -> Trajectory:
    """A trajectory from ``trajectory.csv`` or ``.npz``; when the file has no qdd and jerk (CSV)
    they are forward differences (the acceleration a speedJ stream asks for between samples)
    and ``derived`` is set. Errors name the file and what is wrong with it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"trajectory file not found: {path}")
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: np.asarray(z[k], dtype=np.float64) for k in z.files if k != "columns"}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError, AttributeError) as err:
            raise ValueError(f"{path}: not a trajectory .npz ({type(err).__name__}: {str(err)[:120]})") from None
        missing = [k for k in ("time", "q", "qd") if k not in arrays]
        if missing:
            raise ValueError(f"{path}: missing arrays {missing}")
        time, q, qd = arrays["time"], arrays["q"], arrays["qd"]
        qdd, jerk = arrays.get("qdd"), arrays.get("jerk")
        if time.ndim != 1:
            raise ValueError(f"{path}: array 'time' has shape {time.shape}, expected (T,) (one time per sample)")
        for name, a in (("q", q), ("qd", qd), ("qdd", qdd), ("jerk", jerk)):
            if a is not None and a.shape != (len(time), N_UR):
                raise ValueError(f"{path}: array '{name}' has shape {a.shape}, expected ({len(time)}, {N_UR}) "
                                 f"(T = {len(time)} samples of 'time', {N_UR} UR joints)")
    else:
        num = read_table(path, TRAJECTORY_COLUMNS, "trajectory")
        extra = [c for c in num.columns if c not in TRAJECTORY_COLUMNS]
        if extra:
            raise ValueError(f"{path}:1: unexpected columns {extra} (a trajectory CSV has exactly "
                             f"time, q_0..q_5, qd_0..qd_5; nothing else is streamed)")
        time = num["time"].to_numpy(np.float64)
        q = num[[f"q_{i}" for i in range(N_UR)]].to_numpy(np.float64)
        qd = num[[f"qd_{i}" for i in range(N_UR)]].to_numpy(np.float64)
        qdd = jerk = None
    if len(time) < 2:
        raise ValueError(f"{path}: need at least 2 samples, got {len(time)}")
    for name, a in (("time", time), ("q", q), ("qd", qd), ("qdd", qdd), ("jerk", jerk)):
        if a is not None and not np.isfinite(a).all():
            k = int(np.argmax(~np.isfinite(a).reshape(len(a), -1).all(axis=1)))
            raise ValueError(f"{path}: {name} contains NaN or inf (sample {k}, t = {time[k]:g} s)")
    step = np.diff(time)
    if (step <= 0).any() or np.ptp(step) > 1e-6 * max(step.mean(), 1e-12) + 1e-9:
        raise ValueError(f"{path}: time must increase at a constant rate")
    traj = Trajectory(time=time, q=q, qd=qd, qdd=qdd, jerk=jerk, derived=False)
    if qdd is None:
        traj = derived_accelerations(traj)
    elif jerk is None:
        traj.jerk = _forward_difference(qdd, time)
    return traj


def _forward_difference(x: np.ndarray, time: np.ndarray) -> np.ndarray:
    """(x[k+1] - x[k]) / dt per row, the last row 0."""
    return np.vstack([np.diff(x, axis=0) / np.diff(time)[:, None], np.zeros((1, x.shape[1]))])


def derived_accelerations(traj: Trajectory) -> Trajectory:
    """``traj`` with qdd and jerk as forward differences of qd (what a speedJ stream asks for
    between samples), marked ``derived``."""
    qdd = _forward_difference(traj.qd, traj.time)
    return Trajectory(time=traj.time, q=traj.q, qd=traj.qd, qdd=qdd, jerk=_forward_difference(qdd, traj.time),
                      derived=True)
