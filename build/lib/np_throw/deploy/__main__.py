"""``python -m np_throw.deploy --trajectory DIR/trajectory.csv --robot-ip IP [--dry-run] [--log FILE]``.

Reads an exported trajectory (``plan --out``), re-checks the joint limits of the safety gate
(``plan.safety``, np_throw.planning.config), then streams it (see
:mod:`np_throw.deploy.streamer`). ``--dry-run`` validates and runs the loop against a
simulated robot on a virtual clock, without a robot or ur_rtde. The measured run is written
to ``--log`` (default: ``robot_log.csv`` beside the trajectory) in the project's robot-log
layout (``np_throw.ur5e.ROBOT_LOG_COLUMNS``), which ``python -m np_throw.sysid`` reads.
Exit status: 0 completed, 1 refused or aborted (the robot stopped), 2 bad input, 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from np_throw.config import ConfigError, check_sections, load_section
from np_throw.deploy.config import DeployConfig
from np_throw.deploy.robots import SimulatedRobot, connect
from np_throw.deploy.streamer import DeployError, MonotonicClock, VirtualClock, stream
from np_throw.planning.config import PlanConfig
from np_throw.planning.safety import check_joints
from np_throw.ur5e import read_trajectory


def main(argv: list[str] | None = None) -> int:
    """Command line; returns the exit status."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trajectory", type=Path, required=True, help="trajectory.csv or .npz from plan --out")
    p.add_argument("--robot-ip", default=None, help="the robot's address (not needed with --dry-run)")
    p.add_argument("--dry-run", action="store_true", help="validate and simulate; no robot")
    p.add_argument("--log", type=Path, default=None, help="measured run CSV (default: beside the trajectory)")
    p.add_argument("--config", default=None, help="YAML with plan: and deploy: sections (default: the defaults)")
    p.add_argument("overrides", nargs="*", help="deploy.key=value or plan.safety.key=value")
    args = p.parse_args(argv)
    try:
        check_sections(args.overrides, ("deploy", "plan"), "deploy")
        cfg = load_section(DeployConfig, "deploy", args.config, args.overrides)
        plan = load_section(PlanConfig, "plan", args.config, args.overrides)
        if not args.dry_run and not args.robot_ip:
            raise ValueError("--robot-ip: needed unless --dry-run")
        traj = read_trajectory(args.trajectory)
    except (FileNotFoundError, ValueError, ConfigError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    safety = plan.safety
    if traj.derived:  # accelerations are finite differences of qd: allow their sampling error
        safety = replace(safety, tolerance=max(safety.tolerance, cfg.derived_accel_slack))
    violations = check_joints(traj, safety)
    if violations:
        print("refused: the trajectory breaks the safety gate's joint limits:\n  "
              + "\n  ".join(str(v) for v in violations), file=sys.stderr)
        return 1
    summary = args.trajectory.parent / "summary.json"
    if summary.is_file() and not json.loads(summary.read_text()).get("exported", False):
        print(f"refused: {summary} says this trajectory was not exported by the safety gate", file=sys.stderr)
        return 1
    log = args.log or args.trajectory.parent / ("robot_log_dry_run.csv" if args.dry_run else "robot_log.csv")
    if args.dry_run:
        robot = SimulatedRobot(traj.q[0], 1.0 / cfg.rate)
        clock = VirtualClock()
    else:
        try:
            robot = connect(args.robot_ip, cfg.rate)
        except ImportError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        clock = MonotonicClock()
    print(f"{'dry run' if args.dry_run else 'streaming'}: {len(traj)} samples at {traj.rate:g} Hz "
          f"({traj.time[-1]:.2f} s), start pose {traj.q[0].round(4).tolist()}")
    try:
        res = stream(traj, robot, cfg, clock, log=log, progress=sys.stderr.isatty())
    except KeyboardInterrupt:
        print(f"interrupted: the robot was stopped; partial log in {log}", file=sys.stderr)
        return 130
    except (DeployError, RuntimeError) as err:
        print(f"aborted: {err}; the robot was stopped; log in {log}", file=sys.stderr)
        return 1
    finally:
        robot.close()
    print(f"{res.status}: {res.samples_sent} samples sent, max tracking error {res.max_tracking_error:.4f} rad, "
          f"worst period start {1e3 * res.max_late:.2f} ms late; wrote {res.log}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
