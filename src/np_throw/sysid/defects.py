"""Failures of real robot logs, injected into copies of clean ones: the test data of the quality
check (:mod:`np_throw.sysid.quality`) and of docs/sysid.md, "Logs with failures".

    python -m np_throw.sysid.defects --measured ../shared/data/ur5e_real --out DIR stop=0,1 glitch=5

Each defect takes a log and returns it changed as the failure would change what the robot
writes; ``DEFECTS`` maps names to them. The command writes every log of ``--measured`` to
``--out`` (hardware layout), the ``NAME=i,j`` defects applied to the logs ``i, j`` (sorted by
file name), and ``defects.json``: what was injected where and when.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from np_throw.cli import fail, run_main
from np_throw.paths import check_output_dir
from np_throw.sysid.logs import LogError, RobotLog, read_log, write_hardware_log

AT = {"stop": 1.0, "bad_row": 1.0, "repeat": 1.5, "time_back": 1.5, "glitch": 2.0, "gap": 1.5}  # s after the start


def _row(log: RobotLog, t: float) -> int:
    """The first sample at or after ``t`` s from the log's start."""
    return int(np.searchsorted(log.time - log.time[0], t))


def _rows(log: RobotLog, index: np.ndarray) -> RobotLog:
    """The samples ``index`` (which may repeat or reorder them)."""
    arrays = {a: getattr(log, a)[index] for a in ("q_meas", "qd_meas", "q_cmd", "qd_cmd", "jerk_cmd")
              if getattr(log, a) is not None}
    return replace(log, time=log.time[index], lines=None, **arrays)


def stop(log: RobotLog, t: float = AT["stop"]) -> RobotLog:
    """A protective stop at ``t``: the measured joints frozen where they are, their velocities 0,
    while the command goes on."""
    k = _row(log, t)
    q, qd = log.q_meas.copy(), log.qd_meas.copy()
    q[k:], qd[k:] = q[k], 0.0
    return replace(log, q_meas=q, qd_meas=qd)


def bad_row(log: RobotLog, t: float = AT["bad_row"], joint: int = 4) -> RobotLog:
    """A NaN in one measured position at ``t``."""
    q = log.q_meas.copy()
    q[_row(log, t), joint] = np.nan
    return replace(log, q_meas=q)


def repeat(log: RobotLog, t: float = AT["repeat"]) -> RobotLog:
    """The sample at ``t`` written twice."""
    k = _row(log, t)
    return _rows(log, np.r_[np.arange(k + 1), k, np.arange(k + 1, len(log.time))])


def time_back(log: RobotLog, t: float = AT["time_back"], back: float = 0.2) -> RobotLog:
    """A stale sample from ``back`` s earlier written after the one at ``t`` (time goes back)."""
    k, j = _row(log, t), _row(log, t - back)
    return _rows(log, np.r_[np.arange(k + 1), j, np.arange(k + 1, len(log.time))])


def glitch(log: RobotLog, t: float = AT["glitch"], size: float = 0.4, joint: int = 1) -> RobotLog:
    """One measured position off by ``size`` rad at ``t`` (an encoder or bus glitch)."""
    q = log.q_meas.copy()
    q[_row(log, t), joint] += size
    return replace(log, q_meas=q)


def gap(log: RobotLog, t: float = AT["gap"], samples: int = 3) -> RobotLog:
    """``samples`` samples from ``t`` on lost (dropped packets)."""
    k = _row(log, t)
    return _rows(log, np.r_[np.arange(k), np.arange(k + samples, len(log.time))])


def offset(log: RobotLog, late: float = 0.1) -> RobotLog:
    """The measurement ``late`` s behind its own clock (a command and a measurement out of step):
    each measured sample is the state ``late`` earlier, held at the start."""
    from np_throw.sysid.dataset import hermite

    q, qd = hermite(log.time, log.q_meas, log.qd_meas, log.time - late)
    return replace(log, q_meas=q, qd_meas=qd)


def dead_joint(log: RobotLog, joint: int = 2) -> RobotLog:
    """A joint whose measured position never changes (a dead encoder, a column of constants)."""
    q, qd = log.q_meas.copy(), log.qd_meas.copy()
    q[:, joint], qd[:, joint] = q[0, joint], 0.0
    return replace(log, q_meas=q, qd_meas=qd)


DEFECTS: dict[str, Callable[[RobotLog], RobotLog]] = {
    "stop": stop, "bad_row": bad_row, "repeat": repeat, "time_back": time_back, "glitch": glitch, "gap": gap,
    "offset": offset, "dead_joint": dead_joint}


def parse_plan(items: list[str], n: int) -> dict[int, list[str]]:
    """``NAME=i,j`` items -> {log index: [defect names]}; errors name the item."""
    plan: dict[int, list[str]] = {}
    for item in items:
        name, eq, idx = item.partition("=")
        if name not in DEFECTS or not eq:
            raise ValueError(f"{item!r}: expected NAME=i[,j...] with NAME one of {sorted(DEFECTS)}")
        try:
            which = [int(i) for i in idx.split(",")]
        except ValueError:
            raise ValueError(f"{item!r}: log indices are integers, e.g. {name}=0,1") from None
        for i in which:
            if not 0 <= i < n:
                raise ValueError(f"{item!r}: log {i} does not exist ({n} logs, 0..{n - 1})")
            plan.setdefault(i, []).append(name)
    return plan


def inject(measured: Path, out: Path, items: list[str]) -> list[dict]:
    """Write the logs of ``measured`` to ``out`` with the defects ``items``; returns (and writes
    to ``out/defects.json``) what was injected where."""
    files = sorted(measured.glob("*.csv")) if measured.is_dir() else [measured]
    if not files:
        raise LogError(f"no CSV files in {measured}")
    plan = parse_plan(items, len(files))
    check_output_dir(out, "--out")
    if any(out.resolve() == f.parent.resolve() for f in files):
        raise ValueError(f"--out {out}: holds the measured logs; give another directory")
    out.mkdir(parents=True, exist_ok=True)
    done = []
    for i, f in enumerate(files):
        log = read_log(f)
        for name in plan.get(i, []):
            log = DEFECTS[name](log)
            done.append({"file": f.name, "defect": name, "t_s": AT.get(name)})
        write_hardware_log(out / f.name, log)
    (out / "defects.json").write_text(json.dumps(done, indent=2))
    return done


def main(argv: list[str] | None = None) -> None:
    """Command line."""
    p = argparse.ArgumentParser(prog="python -m np_throw.sysid.defects", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--measured", type=Path, required=True, help="a directory of clean logs (or one log)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("defects", nargs="*", help=f"NAME=i[,j...], NAME one of {', '.join(DEFECTS)} (none: clean copies "
                   "through the same writer, the control of a comparison)")
    args = p.parse_args(argv)
    try:
        done = inject(args.measured, args.out, args.defects)
    except (LogError, ValueError, OSError) as err:
        fail(err)
    for d in done:
        print(f"{d['file']}: {d['defect']}" + (f" at {d['t_s']} s" if d["t_s"] is not None else ""))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_main(main)  # Ctrl-C: one line 'interrupted', 130
