"""The quality check of measured logs before any fit: what a robot's own logs hold besides the
motion (``sysid fit`` and ``diagnose`` run it on every log; docs/sysid.md, "Logs with failures").

Per log, in this order, each finding with its time (and file line where it has one):

1. **bad rows**: a cell that is not a finite number or beyond a UR joint's range (a corrupt
   value): the row is dropped;
2. **time**: a sample at or before the time of the one before it (a repeated sample, time going
   back): dropped;
3. **glitches**: a sample whose measured position steps off the path its measured velocities
   integrate, and back (``quality.glitch``; the real logs stay within 0.011 rad): dropped;
4. **gaps** (dropped samples): a sampling step longer than ``quality.gap_factor`` x the median.
   Up to ``quality.max_gap`` it is bridged (the command is interpolated across it, as between any
   two rows); a longer one cuts the log, the longer side kept;
5. **protective or emergency stop**: every measured joint frozen (within ``quality.freeze_q``,
   velocities below ``quality.freeze_qd``) for ``quality.stop_time`` while the command moves: the
   log is cut ``quality.stop_margin`` before the freeze (the robot brakes into it), kept before;
6. **a joint that never moves**: a joint commanded over ``quality.min_range`` whose measured
   position stays within ``quality.freeze_q``: the log is refused (a dead encoder or column);
7. **command and measurement out of step**: the constant time offset between them is estimated
   for every log (the servo lag of a healthy robot is one); a log whose offset differs from the
   median of the set by more than ``quality.max_offset`` has its measurement shifted back in step.

A log with more than ``quality.max_dropped`` of its rows dropped, or less than
``quality.min_duration`` left, is refused. Logs whose measured joints follow another joint's
command or the wrong sign (:func:`check_tracking`) are an error: that is the layout of the
file, not a failure of one recording. Nothing is dropped or cut silently: every log gets a
:class:`LogReport` (``report.json["logs"]``), and each affected log one line on stdout.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from np_throw.sysid.config import QualityConfig
from np_throw.sysid.dataset import hermite
from np_throw.sysid.logs import Q_PLAUSIBLE, QD_PLAUSIBLE, LogError, RobotLog
from np_throw.ur5e import N_UR, UR_JOINTS

ARRAYS = ("q_meas", "qd_meas", "q_cmd", "qd_cmd", "jerk_cmd")
OFFSET_STEP = 0.002  # s: the grid the time offset is searched on


@dataclass
class LogReport:
    """What the check found in one log and what was done: ``action`` is ``kept``, ``cut`` or
    ``refused``; ``kept_s`` the kept span (s, the file's clock); ``offset_s`` the estimated time
    from a command to the measurement that follows it."""

    file: str
    rows: int
    found: list[dict[str, Any]] = field(default_factory=list)
    action: str = "kept"
    why: str = ""
    rows_kept: int = 0
    kept_s: list[float] = field(default_factory=list)
    offset_s: float | None = None

    def note(self, what: str, t: float | None, detail: str, line: int | None = None, **extra: Any) -> None:
        """Record a finding at time ``t`` (s; None where the time itself is bad)."""
        self.found.append({"what": what, "t_s": None if t is None else round(float(t), 4),
                           **({"line": int(line)} if line is not None else {}), "detail": detail, **extra})

    @property
    def affected(self) -> bool:
        """Whether anything was found."""
        return bool(self.found) or self.action != "kept"

    def line(self) -> str:
        """The one line stdout gets for an affected log."""
        def at(f: dict[str, Any]) -> str:
            where = [f"{f['t_s']:.2f} s"] if f["t_s"] is not None else []
            where += [f"line {f['line']}"] if "line" in f else []
            return f"{', '.join(where)}: " if where else ""

        what = "; ".join(at(f) + f["detail"] for f in self.found[:4])
        more = f"; and {len(self.found) - 4} more" if len(self.found) > 4 else ""
        if self.action == "refused":
            return f"{self.file}: {what}{more} -> refused ({self.why})"
        span = f" {self.kept_s[0]:.2f}-{self.kept_s[1]:.2f} s," if self.kept_s else ""
        return f"{self.file}: {what}{more} -> {self.action}:{span} {self.rows_kept} of {self.rows} rows"

    def as_dict(self) -> dict[str, Any]:
        """The entry of ``report.json["logs"]``."""
        return {"file": self.file, "action": self.action, **({"why": self.why} if self.why else {}),
                "rows": self.rows, "rows_kept": self.rows_kept, "kept_s": [round(v, 4) for v in self.kept_s],
                "offset_s": None if self.offset_s is None else round(self.offset_s, 4), "found": self.found}


def _take(log: RobotLog, keep: np.ndarray) -> RobotLog:
    """``log`` with the rows ``keep`` (a boolean mask or indices) only."""
    parts = {a: getattr(log, a)[keep] for a in ARRAYS if getattr(log, a) is not None}
    return replace(log, time=log.time[keep], lines=None if log.lines is None else log.lines[keep], **parts)


def _line(log: RobotLog, k: int) -> int | None:
    return None if log.lines is None else int(log.lines[k])


def _bad_rows(log: RobotLog, rep: LogReport) -> RobotLog:
    """Drop rows with a non-finite cell or a value beyond a UR joint's range."""
    bad = ~np.isfinite(log.time)
    why = np.full(len(log.time), "", dtype=object)
    for name, bound in (("q_meas", Q_PLAUSIBLE), ("q_cmd", Q_PLAUSIBLE), ("qd_meas", QD_PLAUSIBLE),
                        ("qd_cmd", QD_PLAUSIBLE), ("jerk_cmd", None)):
        a = getattr(log, name)
        if a is None:
            continue
        wrong = ~np.isfinite(a) if bound is None else ~(np.abs(a) <= bound)  # NaN fails the comparison
        for k in np.nonzero(wrong.any(axis=1) & ~bad)[0]:
            j = int(np.argmax(wrong[k]))
            v = a[k, j]
            why[k] = f"{name}_{j} = {v:.6g}" + ("" if not np.isfinite(v) else " beyond a UR joint's range")
        bad |= wrong.any(axis=1)
    for k in np.nonzero(~np.isfinite(log.time))[0]:
        why[k] = f"time = {log.time[k]}"
    for k in np.nonzero(bad)[0]:
        rep.note("bad row", log.time[k] if np.isfinite(log.time[k]) else None, f"bad row ({why[k]}), dropped",
                 _line(log, k))
    return _take(log, ~bad)


def _time_order(log: RobotLog, rep: LogReport) -> RobotLog:
    """Drop samples at or before the time of the last one kept (repeated, or time going back)."""
    keep = np.ones(len(log.time), dtype=bool)
    latest = -np.inf
    for k, t in enumerate(log.time):
        if t > latest:
            latest = t
            continue
        keep[k] = False
        what = "repeated sample" if t == latest else f"a sample {latest - t:.3g} s back in time ({t:.4g} s)"
        rep.note("time", latest, f"{what}, dropped", _line(log, k))
    return _take(log, keep)


def _integration_error(log: RobotLog) -> np.ndarray:
    """Per step k-1 -> k: the largest joint's |measured position step - the trapezoidal
    integral of the measured velocities| (rad), [T - 1]."""
    dt = np.diff(log.time)[:, None]
    return np.abs(np.diff(log.q_meas, axis=0) - 0.5 * (log.qd_meas[1:] + log.qd_meas[:-1]) * dt).max(axis=1)


def _glitches(log: RobotLog, rep: LogReport, gap: np.ndarray, cfg: QualityConfig) -> np.ndarray:
    """Rows to drop as glitches: both the step into them and the step out off the integrated path
    (steps across a gap are not judged)."""
    err = np.where(gap, 0.0, _integration_error(log))
    off = err > cfg.glitch
    glitch = np.zeros(len(log.time), dtype=bool)
    glitch[1:-1] = off[:-1] & off[1:]
    if len(off) and off[-1] and not (len(off) > 1 and off[-2]):
        glitch[-1] = True  # the last sample has no step out
    for k in np.nonzero(glitch)[0]:
        e = max(err[k - 1], err[k] if k < len(err) else 0.0)
        rep.note("glitch", log.time[k], f"glitch (measured position {e:.3g} rad off its velocities), dropped",
                 _line(log, k))
    return glitch


def _gaps(log: RobotLog, rep: LogReport, cfg: QualityConfig) -> tuple[RobotLog, np.ndarray]:
    """Judge each gap: bridge the short ones, cut at a long one (the longer side kept). Returns
    the log and the steps that are gaps."""
    dt = np.diff(log.time)
    period = float(np.median(dt))
    gap = dt > cfg.gap_factor * period
    long = gap & (dt > cfg.max_gap)
    for k in np.nonzero(gap)[0]:
        missing = max(1, int(round(dt[k] / period)) - 1)
        what = "cut" if long[k] else "bridged"
        rep.note("gap", log.time[k], f"gap of {dt[k]:.3g} s (~{missing} samples missing), {what}",
                 _line(log, k + 1))
    if not long.any():
        return log, gap
    rep.action = "cut"
    edges = np.concatenate([[0], np.nonzero(long)[0] + 1, [len(log.time)]])
    spans = [(edges[i], edges[i + 1]) for i in range(len(edges) - 1)]
    a, b = max(spans, key=lambda s: log.time[s[1] - 1] - log.time[s[0]])
    return _take(log, np.arange(a, b)), gap[a:b - 1]


def _stop(log: RobotLog, rep: LogReport, cfg: QualityConfig) -> RobotLog:
    """Cut the log before the first protective stop: every measured joint frozen for
    ``stop_time`` while the command moves."""
    t, q, qd = log.time, log.q_meas, log.qd_meas
    still = np.all(np.abs(qd) <= cfg.freeze_qd, axis=1)
    n = len(t)
    for a in range(n):
        if not still[a]:
            continue
        b = a
        while b + 1 < n and still[b + 1] and np.all(np.abs(q[b + 1] - q[a]) <= cfg.freeze_q):
            b += 1
        if t[b] - t[a] < cfg.stop_time:
            continue
        moved = np.ptp(log.q_cmd[a:b + 1], axis=0)
        if moved.max() < cfg.move_q:
            continue  # at rest and commanded to rest: no stop
        j = int(np.argmax(moved))
        cut = t[a] - cfg.stop_margin
        rep.note("stop", t[a], f"protective stop: measured joints frozen for {t[b] - t[a]:.2f} s while the command "
                               f"moves ({UR_JOINTS[j]} by {moved[j]:.2f} rad), cut", _line(log, a),
                 frozen_s=round(float(t[b] - t[a]), 4))
        rep.action = "cut"
        return _take(log, t < cut)
    return log


def _dead_joint(log: RobotLog, rep: LogReport, cfg: QualityConfig) -> str:
    """Why the log is refused for a joint commanded to move that never moves ('' when none)."""
    dead = [j for j in range(N_UR) if np.ptp(log.q_cmd[:, j]) >= cfg.min_range
            and np.ptp(log.q_meas[:, j]) <= cfg.freeze_q]
    for j in dead:
        rep.note("dead joint", log.time[0], f"{UR_JOINTS[j]} is commanded over {np.ptp(log.q_cmd[:, j]):.2f} rad and "
                                            "never moves", joint=UR_JOINTS[j])
    return f"{', '.join(UR_JOINTS[j] for j in dead)} never moves" if dead else ""


def time_offset(log: RobotLog, cfg: QualityConfig) -> float | None:
    """The constant time (s) by which the measured positions follow the command: the shift in
    ``[-offset_search, offset_search]`` that brings the moving joints' commanded positions
    nearest (RMS) to the measured ones; None when no joint moves."""
    moving = np.ptp(log.q_cmd, axis=0) >= cfg.min_range
    if not moving.any():
        return None
    t = log.time
    shifts = np.round(np.arange(-cfg.offset_search, cfg.offset_search + OFFSET_STEP / 2, OFFSET_STEP), 6)
    inside = [(t - s >= t[0]) & (t - s <= t[-1]) for s in shifts]
    cost = []
    for s, m in zip(shifts, inside, strict=True):
        q, _ = hermite(t, log.q_cmd[:, moving], log.qd_cmd[:, moving], t[m] - s)
        cost.append(float(np.mean((log.q_meas[m][:, moving] - q) ** 2)) if m.sum() >= 2 else np.inf)
    return float(shifts[int(np.argmin(cost))])


def _shift(log: RobotLog, delta: float) -> RobotLog:
    """The measurement moved earlier by ``delta`` s (q_meas(t) := q_meas(t + delta)), rows
    without a measurement left dropped."""
    t = log.time
    m = (t + delta >= t[0]) & (t + delta <= t[-1])
    q, qd = hermite(t, log.q_meas, log.qd_meas, t[m] + delta)
    out = _take(log, m)
    return replace(out, q_meas=q, qd_meas=qd)


def _distance(log: RobotLog) -> float:
    return float(log.time[-1] - log.time[0]) if len(log.time) else 0.0


def inspect_log(log: RobotLog, cfg: QualityConfig) -> tuple[RobotLog | None, LogReport]:
    """Steps 1-6 of the module docstring on one log read leniently (``read_log(...,
    strict=False)``): the log to use (None when refused) and its report. Raises LogError when
    its joints do not follow their commands (:func:`check_tracking`)."""
    rep = LogReport(log.path, len(log.time))
    refuse = ""
    log = _time_order(_bad_rows(log, rep), rep)
    if len(log.time) >= 3:
        log, gap = _gaps(log, rep, cfg)
        log = _stop(log, rep, cfg)  # a prefix: the steps kept are the first ones
    if len(log.time) >= 3:
        if dead := _dead_joint(log, rep, cfg):  # before tracking: a dead joint follows no command
            rep.action, rep.why = "refused", dead
            return None, rep
        check_tracking([log], cfg)  # the file's layout before glitches: swapped columns would read as ones
        glitch = _glitches(log, rep, gap[:max(0, len(log.time) - 1)], cfg)
        log = _take(log, ~glitch)
    dropped = rep.rows - len(log.time)
    cut = rep.action == "cut"  # set by a long gap or a stop
    if len(log.time) < 3 or _distance(log) < cfg.min_duration:
        refuse = f"{_distance(log):.2f} s left, quality.min_duration is {cfg.min_duration:g} s"
    elif not cut and dropped > cfg.max_dropped * rep.rows:
        refuse = f"{dropped} of {rep.rows} rows dropped, more than quality.max_dropped = {cfg.max_dropped:g}"
    if refuse:
        rep.action, rep.why = "refused", refuse
        return None, rep
    rep.rows_kept, rep.kept_s = len(log.time), [float(log.time[0]), float(log.time[-1])]
    rep.offset_s = time_offset(log, cfg)
    return log, rep


def align(logs: list[RobotLog], reports: list[LogReport], cfg: QualityConfig) -> list[RobotLog]:
    """Step 7: a log whose offset differs from the set's median by more than ``max_offset`` has
    its measurement shifted back in step with the others (needs 3 logs to know which is out)."""
    offsets = [r.offset_s for r in reports if r.offset_s is not None]
    if len(offsets) < 3:
        return logs
    med = float(np.median(offsets))
    out = []
    for log, rep in zip(logs, reports, strict=True):
        if rep.offset_s is not None and abs(rep.offset_s - med) > cfg.max_offset:
            delta = rep.offset_s - med
            log = _shift(log, delta)
            rep.note("offset", None, f"measurement {delta * 1e3:+.0f} ms out of step with its command against the "
                                     f"other logs ({rep.offset_s * 1e3:.0f} ms, median {med * 1e3:.0f} ms), realigned")
            rep.rows_kept, rep.kept_s = len(log.time), [float(log.time[0]), float(log.time[-1])]
        out.append(log)
    return out


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two series (0 when either is constant)."""
    a, b = a - a.mean(), b - b.mean()
    d = float(np.sqrt((a @ a) * (b @ b)))
    return float(a @ b) / d if d > 0 else 0.0


def check_tracking(logs: list[RobotLog], cfg: QualityConfig) -> None:
    """Raise LogError naming the file and joints of the first log whose measured positions do not
    follow their commands: a joint nearer (RMS) to another joint's command than to its own by more
    than ``cfg.swap_margin`` (swapped columns), or a joint commanded over at least
    ``cfg.min_range`` whose measured positions correlate with its command below
    ``cfg.correlation`` (a column of the wrong sign, another motion's log). A fit on such a
    log would identify the model of another arm."""
    for log in logs:
        gaps = np.sqrt(np.mean((log.q_meas[:, :, None] - log.q_cmd[:, None, :]) ** 2, axis=0))  # [meas j, cmd k]
        bad = []
        for j in range(N_UR):
            others = np.where(np.arange(N_UR) == j, np.inf, gaps[j])
            k = int(np.argmin(others))
            nearer = gaps[j, j] - others[k]
            moving = np.ptp(log.q_cmd[:, j]) >= cfg.min_range
            r = _correlation(log.q_meas[:, j], log.q_cmd[:, j]) if moving else 1.0
            if nearer > cfg.swap_margin or r < cfg.correlation:
                what = [f"correlates {r:+.2f} with its command"] if moving else []
                if nearer > cfg.swap_margin:
                    what.append(f"is {nearer:.2f} rad nearer (RMS) to q_cmd_{k} ({UR_JOINTS[k]}) than to it")
                bad.append(f"q_meas_{j} ({UR_JOINTS[j]}) {' and '.join(what)}")
        if bad:
            raise LogError(f"{log.path}: measured positions do not follow their commands: {'; '.join(bad)} "
                           f"(sysid.quality.correlation = {cfg.correlation:g}, sysid.quality.swap_margin = "
                           f"{cfg.swap_margin:g} rad): joints swapped, a column of the wrong sign or another "
                           "motion's log?")


def check_logs(logs: list[RobotLog], cfg: QualityConfig) -> tuple[list[RobotLog], list[LogReport]]:
    """The whole check on leniently read logs: the logs to fit (cut, cleaned, realigned; the
    refused left out) and a report per log, in the order given. Raises LogError when a log's
    joints do not follow their commands or fewer than two logs are left."""
    kept, reports = [], []
    for log in logs:
        clean, rep = inspect_log(log, cfg)
        reports.append(rep)
        if clean is not None:
            kept.append((clean, rep))
    logs_ok = align([k for k, _ in kept], [r for _, r in kept], cfg)
    if len(logs_ok) < 2:
        refused = "; ".join(f"{Path(r.file).name}: {r.why}" for r in reports if r.action == "refused")
        raise LogError(f"{len(logs_ok)} usable logs of {len(logs)} (need 2: one to fit, one to score); refused: "
                       f"{refused or 'none'}")
    return logs_ok, reports
