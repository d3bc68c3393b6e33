"""Measured robot data: the paper's hardware log layout and the project's named-column CSV.

Hardware layout (the paper's robot logs, e.g. ``../shared/data/ur5e_real``): the header line
``Time,gtPos,gtVel,cmdPos,cmdVel,cmdJerk``, then rows of 31 numbers: time, measured joint
positions (6), measured velocities (6), commanded positions (6), commanded velocities (6),
commanded jerks (6), joints in UR order. Logged at ~20 Hz with jittered timestamps.

Project layout (written by ``np_throw.deploy``): named columns ``time``, ``q_cmd_i``,
``qd_cmd_i``, ``q_meas_i``, ``qd_meas_i`` for the six joints (``np_throw.ur5e.ROBOT_LOG_COLUMNS``).

Both read into a ``RobotLog``. A problem with the file's layout is always an error naming the
file and line: missing or extra columns, wrong joint count, an empty file. Read strictly (the
default), so is a problem with a row: a non-number, NaN, a value beyond a UR joint's range,
time that does not increase. Read with ``strict=False`` such cells become NaN and the rows stay,
for :mod:`np_throw.sysid.quality` to find, report and drop. Nothing is dropped silently.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from np_throw.ur5e import N_UR, ROBOT_LOG_COLUMNS

HARDWARE_HEADER = ("Time", "gtPos", "gtVel", "cmdPos", "cmdVel", "cmdJerk")
Q_PLAUSIBLE = 2 * math.pi + 0.1  # rad: a UR joint turns +-360 degrees; beyond is a corrupt value
QD_PLAUSIBLE = 2 * math.pi  # rad/s: twice the UR5e's fastest joint; beyond is a corrupt value


class LogError(ValueError):
    """A measured-data file that cannot be used as it is; the message names file and line."""


@dataclass
class RobotLog:
    """One measured trajectory, joints in UR order: times [T], arrays [T, 6]."""

    path: str
    time: np.ndarray
    q_meas: np.ndarray
    qd_meas: np.ndarray
    q_cmd: np.ndarray
    qd_cmd: np.ndarray
    jerk_cmd: np.ndarray | None = None
    lines: np.ndarray | None = None  # [T] the file line of each sample

    @property
    def name(self) -> str:
        """The file's stem, used in reports."""
        return Path(self.path).stem

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.time[-1] - self.time[0])


def read_log(path: str | Path, strict: bool = True) -> RobotLog:
    """Read a hardware-layout or project-layout CSV (told apart by the header); ``strict``:
    refuse a bad row (else keep it, its bad cells NaN, for ``np_throw.sysid.quality``)."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise LogError(f"{path}:1: empty file")
    header = tuple(c.strip() for c in rows[0])
    if header == HARDWARE_HEADER:
        log = _read_hardware(path, rows, strict)
    elif header[:1] == ("time",) or set(header) & set(ROBOT_LOG_COLUMNS):
        log = _read_named(path, header, rows, strict)
    else:
        raise LogError(f"{path}:1: unknown header {','.join(header)!r}; expected the hardware layout "
                       f"{','.join(HARDWARE_HEADER)!r} or the project's named columns {ROBOT_LOG_COLUMNS[:3]}...")
    if len(log.time) < 2:
        raise LogError(f"{path}: needs at least 2 samples, has {len(log.time)}")
    if strict:
        _check_time(path, log.time, list(log.lines))
        _plausible(log, list(log.lines))
    return log


def _number(path: Path, line: int, what: str, text: str, strict: bool) -> float:
    try:
        v = float(text)
    except ValueError:
        if not strict:
            return math.nan
        raise LogError(f"{path}:{line}: {what} is not a number: {text!r}") from None
    if not math.isfinite(v) and strict:
        raise LogError(f"{path}:{line}: {what} is {text.strip()} (NaN/inf not allowed)")
    return v


def _check_time(path: Path, t: np.ndarray, lines: list[int]) -> None:
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if len(bad):
        i = int(bad[0]) + 1
        raise LogError(f"{path}:{lines[i]}: time {t[i]:.6g} s does not increase (previous {t[i - 1]:.6g} s)")


def _torn(row: list[str], width: int, line: int, lines: int) -> bool:
    """Whether ``row`` is an empty line or, as the file's last, a line cut short (a log cut
    while it was written)."""
    return not row or all(not c.strip() for c in row) or (line == lines and len(row) < width)


def _read_hardware(path: Path, rows: list[list[str]], strict: bool) -> RobotLog:
    width = 1 + 5 * N_UR
    data, lines = [], []
    for n, row in enumerate(rows[1:], start=2):
        if not strict and _torn(row, width, n, len(rows)):  # a bad row for the quality check
            data.append([math.nan] * width)
            lines.append(n)
            continue
        if not row or all(not c.strip() for c in row):
            raise LogError(f"{path}:{n}: empty line")
        if len(row) != width:
            k = (len(row) - 1) / 5
            hint = (f" (time + 5 x {int(k)}: {int(k)} joints, the UR5e has {N_UR})" if k.is_integer()
                    else "")
            raise LogError(f"{path}:{n}: expected {width} numbers (time + 5 x {N_UR} joints), got {len(row)}{hint}")
        names = ["Time"] + [f"{g}[{j}]" for g in HARDWARE_HEADER[1:] for j in range(N_UR)]
        data.append([_number(path, n, names[i], c, strict) for i, c in enumerate(row)])
        lines.append(n)
    a = np.array(data, dtype=np.float64).reshape(-1, width)
    blocks = [a[:, 1 + k * N_UR:1 + (k + 1) * N_UR] for k in range(5)]
    return RobotLog(str(path), a[:, 0], blocks[0], blocks[1], blocks[2], blocks[3], blocks[4], np.array(lines))


def _read_named(path: Path, header: tuple[str, ...], rows: list[list[str]], strict: bool) -> RobotLog:
    missing = [c for c in ROBOT_LOG_COLUMNS if c not in header]
    extra = [c for c in header if c not in ROBOT_LOG_COLUMNS]
    if missing or extra:
        raise LogError(f"{path}:1: columns do not match the project layout: missing {missing}, extra {extra}")
    if len(set(header)) != len(header):
        raise LogError(f"{path}:1: repeated column names")
    data, lines = [], []
    for n, row in enumerate(rows[1:], start=2):
        if not strict and _torn(row, len(header), n, len(rows)):
            data.append([math.nan] * len(header))
            lines.append(n)
            continue
        if len(row) != len(header):
            raise LogError(f"{path}:{n}: expected {len(header)} values, got {len(row)}")
        data.append([_number(path, n, header[i], c, strict) for i, c in enumerate(row)])
        lines.append(n)
    a = np.array(data, dtype=np.float64).reshape(-1, len(header))
    col = {c: a[:, header.index(c)] for c in header}

    def block(prefix: str) -> np.ndarray:
        return np.stack([col[f"{prefix}_{j}"] for j in range(N_UR)], axis=1)

    return RobotLog(str(path), col["time"], block("q_meas"), block("qd_meas"), block("q_cmd"), block("qd_cmd"),
                    lines=np.array(lines))


def _plausible(log: RobotLog, lines: list[int]) -> RobotLog:
    """``log``, or a LogError naming the line and column of the first joint angle beyond
    ``Q_PLAUSIBLE`` or speed beyond ``QD_PLAUSIBLE`` (a corrupt value would dominate any fit)."""
    for name, values, bound in (("q_meas", log.q_meas, Q_PLAUSIBLE), ("q_cmd", log.q_cmd, Q_PLAUSIBLE),
                                ("qd_meas", log.qd_meas, QD_PLAUSIBLE), ("qd_cmd", log.qd_cmd, QD_PLAUSIBLE)):
        bad = np.abs(values) > bound
        if bad.any():
            k, j = np.unravel_index(int(np.argmax(bad)), bad.shape)
            raise LogError(f"{log.path}:{lines[k]}: {name}_{j} = {values[k, j]:.6g} is beyond a UR joint's "
                           f"range (|value| <= {bound:.3g}): a corrupt value, not a measurement")
    return log


def write_hardware_log(path: str | Path, log: RobotLog) -> None:
    """Write ``log`` in the paper's hardware layout (jerk column zeros when unknown)."""
    jerk = log.jerk_cmd if log.jerk_cmd is not None else np.zeros_like(log.q_cmd)
    a = np.column_stack([log.time, log.q_meas, log.qd_meas, log.q_cmd, log.qd_cmd, jerk])
    with Path(path).open("w", newline="") as fh:
        fh.write(",".join(HARDWARE_HEADER) + "\n")
        np.savetxt(fh, a, delimiter=",", fmt="%.9g")
