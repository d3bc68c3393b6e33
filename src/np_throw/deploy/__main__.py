"""``python -m np_throw.deploy --trajectory DIR/trajectory.csv --robot-ip IP [--dry-run] [--log FILE]``.

Streams an exported trajectory (``plan --out``) to the robot, after checks that nothing the
safety gate did not pass reaches it:

1. the trajectory is the one the gate passed: ``summary.json`` beside it says it was exported
   and holds its sha256 (a refused plan, a hand-edited file or a file from elsewhere is refused;
   ``--unplanned`` streams a hand-made one after the checks below alone);
2. the kinematic gate again: joint position, velocity and acceleration limits (exact; only the
   acceleration of a CSV, a finite difference, gets ``deploy.derived_accel_slack``), continuity
   (each row's q step is the integral of its qd), the commanded end-effector speed and the
   clearance of the arm and tray to the stand and the floor, on the model of ``env:`` in
   ``--config`` (default: the paper's);
3. the stream's rate and rest at both ends (``np_throw.deploy.streamer``).

``--dry-run`` runs the loop against a simulated robot on a virtual clock, without a robot or
ur_rtde. The measured run is written to ``--log`` (default: ``robot_log.csv`` beside the
trajectory) in the project's robot-log layout (``np_throw.ur5e.ROBOT_LOG_COLUMNS``), which
``python -m np_throw.sysid`` reads.
Exit status: 0 completed, 1 refused (the robot did not move) or aborted (the robot was
stopped), 2 bad input, 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from np_throw.cli import EXIT_BAD_INPUT, EXPECTED_ERRORS
from np_throw.config import check_sections, load_section
from np_throw.deploy.config import DeployConfig
from np_throw.deploy.robots import SimulatedRobot, connect
from np_throw.deploy.streamer import DeployError, MonotonicClock, RefusedBeforeMotion, VirtualClock, stream
from np_throw.envs.config import EnvConfig, load_env_config
from np_throw.planning.config import PlanConfig
from np_throw.planning.geometry import ThrowGeometry
from np_throw.planning.safety import Violation, check_clearance, check_ee_speed, check_joints
from np_throw.ur5e import (
    SUMMARY_FILE,
    UR_HELD,
    Trajectory,
    derived_accelerations,
    file_sha256,
    joint_map,
    read_trajectory,
    ur_to_planar,
)

EXIT_REFUSED = 1


def planned_wrist(path: Path) -> str | None:
    """The model wrist (``env.robot.wrist``) the plan beside ``path`` was made with, if it says."""
    try:
        data = json.loads((path.parent / SUMMARY_FILE).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError):
        return None
    wrist = data.get("robot_wrist") if isinstance(data, dict) else None
    return wrist if isinstance(wrist, str) else None


def seal_problem(path: Path) -> str | None:
    """Why ``path`` is not a trajectory the safety gate exported (None: it is): no summary.json
    beside it, a summary of a refused plan, or a file whose sha256 the summary does not hold."""
    summary = path.parent / SUMMARY_FILE
    if not summary.is_file():
        return f"no {SUMMARY_FILE} beside {path}: not exported by plan (pass --unplanned to stream it anyway)"
    try:
        data = json.loads(summary.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as err:
        return f"{summary}: not readable ({err})"
    if not isinstance(data, dict) or not isinstance(data.get("trajectory", {}), dict):
        return f"{summary}: not a plan summary"
    if not data.get("exported", False):
        return f"{summary} says this plan was refused by the safety gate (nothing was exported)"
    sealed = (data.get("trajectory", {}).get("sha256") or {}).get(path.name)
    if sealed is None:
        return f"{summary} holds no sha256 of {path.name} (an export of an older version: plan it again)"
    if sealed != file_sha256(path):
        return f"{path} is not the file the safety gate passed (its sha256 differs from {summary}'s)"
    return None


def kinematic_gate(traj: Trajectory, plan: PlanConfig, env: EnvConfig, accel_tolerance: float | None,
                   derived_slack: float = 0.01) -> list[Violation]:
    """The checks of the safety gate that need no simulation: joints, continuity, the commanded
    end-effector speed and the clearance of the arm and the tray (not the object)."""
    out = check_joints(traj, plan.safety, accel_tolerance)
    if not traj.derived:  # the accelerations a file carries are its word: check those of its qd too
        out += [v for v in check_joints(derived_accelerations(traj), plan.safety, accel_tolerance=derived_slack)
                if v.limit == "joint_acceleration"]
    geom = ThrowGeometry(env, [g for g in plan.clearance_pairs if g != "object"])
    q = ur_to_planar(traj.q, plan)
    out += check_ee_speed(traj.time, geom.ee_speed(q, traj.qd[:, 1:4]), plan.safety, "commanded")
    out += check_clearance(geom.clearance(traj.time, q), plan.safety)
    held = list(UR_HELD)
    off = np.abs(traj.q[:, held] - joint_map(plan)[1]).max()
    if off > plan.safety.continuity_tolerance:
        out.append(Violation("joint_position", "base, wrist_2, wrist_3 (held joints) away from plan.ur_held",
                             float(off), plan.safety.continuity_tolerance, float("nan")))
    moving = np.abs(traj.qd[:, held]).max()
    if moving > 0:
        out.append(Violation("joint_velocity", "base, wrist_2, wrist_3 (held joints) commanded to move",
                             float(moving), 0.0, float("nan")))
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line; returns the exit status."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trajectory", type=Path, required=True, help="trajectory.csv or .npz from plan --out")
    p.add_argument("--robot-ip", default=None, help="the robot's address (not needed with --dry-run)")
    p.add_argument("--dry-run", action="store_true", help="validate and simulate; no robot")
    p.add_argument("--unplanned", action="store_true",
                   help="stream a trajectory without plan's summary.json (after the kinematic gate)")
    p.add_argument("--log", type=Path, default=None, help="measured run CSV (default: beside the trajectory)")
    p.add_argument("--config", default=None, help="YAML with env:, plan: and deploy: sections (default: the defaults)")
    p.add_argument("overrides", nargs="*", help="deploy.key=value or plan.safety.key=value")
    args = p.parse_args(argv)
    try:
        check_sections(args.overrides, ("deploy", "plan"), "deploy")
        cfg = load_section(DeployConfig, "deploy", args.config, args.overrides)
        wrist = planned_wrist(args.trajectory)  # a planned stream is checked on its own model's wrist
        env = load_env_config(args.config, [] if wrist is None else [f"env.robot.wrist={wrist}"])
        plan = load_section(PlanConfig, "plan", args.config, args.overrides).for_wrist(env.robot.wrist)
        if not args.dry_run and not args.robot_ip:
            raise ValueError("--robot-ip: needed unless --dry-run")
        traj = read_trajectory(args.trajectory)
    except EXPECTED_ERRORS as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    problem = seal_problem(args.trajectory)
    unsealed = not (args.trajectory.parent / SUMMARY_FILE).exists()
    if problem is not None and not (args.unplanned and unsealed):  # --unplanned never overrides a refusal
        print(f"refused (the robot did not move): {problem}", file=sys.stderr)
        return EXIT_REFUSED
    violations = kinematic_gate(traj, plan, env, cfg.derived_accel_slack if traj.derived else None,
                                cfg.derived_accel_slack)
    if violations:
        print("refused (the robot did not move): the trajectory breaks the safety gate:\n  "
              + "\n  ".join(str(v) for v in violations), file=sys.stderr)
        return EXIT_REFUSED

    log = args.log or args.trajectory.parent / ("robot_log_dry_run.csv" if args.dry_run else "robot_log.csv")
    if args.dry_run:
        robot = SimulatedRobot(traj.q[0], 1.0 / cfg.rate)
        clock = VirtualClock()
    else:
        try:
            robot = connect(args.robot_ip, cfg.rate)
        except (ImportError, RuntimeError, OSError) as err:  # no ur_rtde, or no robot at that address
            print(f"error: {err}", file=sys.stderr)
            return EXIT_BAD_INPUT
        clock = MonotonicClock()
    print(f"{'dry run' if args.dry_run else 'streaming'}: {len(traj)} samples at {traj.rate:g} Hz "
          f"({traj.time[-1]:.2f} s), start pose {traj.q[0].round(4).tolist()}")
    try:
        res = stream(traj, robot, cfg, clock, log=log, progress=sys.stderr.isatty())
    except KeyboardInterrupt:
        print(f"interrupted: the robot was stopped; partial log in {log}", file=sys.stderr)
        return 130
    except RefusedBeforeMotion as err:
        print(f"refused (the robot did not move): {err}", file=sys.stderr)
        return EXIT_REFUSED
    except (DeployError, RuntimeError) as err:
        where = f"log in {log}" if log.is_file() else "no log was written"
        print(f"aborted: {err}; the robot was stopped; {where}", file=sys.stderr)
        return EXIT_REFUSED
    finally:
        robot.close()
    print(f"{res.status}: {res.samples_sent} samples sent, max tracking error {res.max_tracking_error:.4f} rad, "
          f"worst period start {1e3 * res.max_late:.2f} ms late; wrote {res.log}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
