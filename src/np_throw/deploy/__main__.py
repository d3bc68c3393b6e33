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
trajectory, ``robot_log_dry_run.csv`` with ``--dry-run``) in the project's robot-log layout
(``np_throw.ur5e.ROBOT_LOG_COLUMNS``), which ``python -m np_throw.sysid`` reads. It is checked
before anything moves: a ``.csv`` file that can be written, never the trajectory, its ``.csv`` /
``.npz`` sibling, its ``summary.json`` or the ``--config`` file.
Exit status: 0 completed, 1 refused (the robot did not move) or aborted (the robot was
stopped), 2 bad input, 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from np_throw.cli import EXIT_BAD_INPUT, EXPECTED_ERRORS, run_main
from np_throw.config import check_sections, load_section
from np_throw.deploy.config import DeployConfig
from np_throw.deploy.robots import SimulatedRobot, connect
from np_throw.deploy.streamer import DeployError, MonotonicClock, RefusedBeforeMotion, VirtualClock, stream
from np_throw.envs.config import EnvConfig, load_env_config
from np_throw.paths import check_output_file
from np_throw.planning.config import PlanConfig
from np_throw.planning.geometry import ThrowGeometry
from np_throw.planning.safety import Violation, check_clearance, check_ee_speed, check_joints
from np_throw.ur5e import (
    SUMMARY_FILE,
    TRAJECTORY_FILES,
    UR_HELD,
    WRIST_MAPS,
    Trajectory,
    derived_accelerations,
    file_sha256,
    joint_map,
    read_trajectory,
    ur_to_planar,
)

EXIT_REFUSED = 1


SHA256_HEX = re.compile(r"[0-9a-f]{64}")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object's pairs as a dict; a key given twice is refused (json keeps the last)."""
    keys = [k for k, _ in pairs]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise ValueError(f"key {twice[0]!r} given twice")
    return dict(pairs)


def _shown(value: Any) -> str:
    text = json.dumps(value)
    return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def read_summary(summary: Path) -> dict[str, Any]:
    """``summary.json`` with the fields deploy relies on type-checked: ``exported`` the JSON boolean,
    ``robot_wrist`` (if there) a known wrist, ``trajectory`` (if there) a mapping whose ``sha256``
    (if there) maps file names to 64-digit hex digests. Raises ValueError naming the file and field."""
    try:
        data = json.loads(summary.read_text(), object_pairs_hook=_unique_keys)
    except (ValueError, UnicodeDecodeError, OSError) as err:  # json.JSONDecodeError is a ValueError
        raise ValueError(f"{summary}: not readable ({str(err).splitlines()[0] if str(err) else type(err).__name__})") \
            from None
    if not isinstance(data, dict):
        raise ValueError(f"{summary}: not a plan summary (a JSON object expected, got {_shown(data)})")
    if not isinstance(data.get("exported"), bool):
        got = _shown(data["exported"]) if "exported" in data else "nothing"
        raise ValueError(f"{summary}: field 'exported' must be the JSON boolean true or false, got {got}")
    if "robot_wrist" in data and not (isinstance(data["robot_wrist"], str) and data["robot_wrist"] in WRIST_MAPS):
        raise ValueError(f"{summary}: field 'robot_wrist' must be one of {sorted(WRIST_MAPS)}, "
                         f"got {_shown(data['robot_wrist'])}")
    traj = data.get("trajectory", {})
    if not isinstance(traj, dict):
        raise ValueError(f"{summary}: field 'trajectory' must be a mapping, got {_shown(traj)}")
    sha = traj.get("sha256", {})
    if not isinstance(sha, dict):
        raise ValueError(f"{summary}: field 'trajectory.sha256' must be a mapping of file name to sha256, "
                         f"got {_shown(sha)}")
    for name, digest in sha.items():
        if not (isinstance(digest, str) and SHA256_HEX.fullmatch(digest)):
            raise ValueError(f"{summary}: field 'trajectory.sha256.{name}' must be a sha256 "
                             f"(64 lower-case hex digits), got {_shown(digest)}")
    return data


def planned_wrist(path: Path) -> str | None:
    """The model wrist (``env.robot.wrist``) the plan beside ``path`` was made with, if its
    summary says (None without one, or with one :func:`seal_problem` refuses)."""
    summary = path.parent / SUMMARY_FILE
    if not summary.is_file():
        return None
    try:
        return read_summary(summary).get("robot_wrist")
    except ValueError:
        return None


def seal_problem(path: Path) -> str | None:
    """Why ``path`` is not a trajectory the safety gate exported (None: it is): no summary.json
    beside it, one that is malformed (a field of the wrong type, see :func:`read_summary`), a
    summary of a refused plan, or a file whose sha256 the summary does not hold."""
    summary = path.parent / SUMMARY_FILE
    if not summary.is_file():
        return f"no {SUMMARY_FILE} beside {path}: not exported by plan (pass --unplanned to stream it anyway)"
    try:
        data = read_summary(summary)
    except ValueError as err:
        return str(err)
    if data["exported"] is not True:
        return f"{summary} says this plan was refused by the safety gate (nothing was exported)"
    sealed = data.get("trajectory", {}).get("sha256", {}).get(path.name)
    if sealed is None:
        return f"{summary} holds no sha256 of {path.name} (an export of an older version: plan it again)"
    if sealed != file_sha256(path):
        return f"{path} is not the file the safety gate passed (its sha256 differs from {summary}'s)"
    return None


def check_log(log: Path, trajectory: Path, config: str | Path | None, given: bool) -> Path:
    """``log`` as a CSV the run may write, checked before anything moves: never the trajectory,
    its .csv / .npz siblings or its summary.json (the sealed export), nor the config."""
    inputs: list[Path] = [trajectory, trajectory.with_suffix(".csv"), trajectory.with_suffix(".npz"),
                          *(trajectory.parent / n for n in (*TRAJECTORY_FILES, SUMMARY_FILE))]
    if config is not None:
        inputs.append(Path(config))
    return check_output_file(log, "--log" if given else "--log (default)", suffixes=(".csv",), protect=inputs)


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
    p = argparse.ArgumentParser(prog="python -m np_throw.deploy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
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
        log = check_log(args.log or args.trajectory.parent / ("robot_log_dry_run.csv" if args.dry_run
                                                               else "robot_log.csv"),
                        args.trajectory, args.config, args.log is not None)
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
    except OSError as err:  # checked before the start, the log could still not be written (a full disk)
        print(f"error: the run completed but its log {log} could not be written ({err.strerror or err}); "
              "the robot moved and was stopped", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        robot.close()
    print(f"{res.status}: {res.samples_sent} samples sent, max tracking error {res.max_tracking_error:.4f} rad, "
          f"worst period start {1e3 * res.max_late:.2f} ms late; wrote {res.log}")
    return 0


if __name__ == "__main__":
    run_main(lambda: sys.exit(main()))  # Ctrl-C before the stream: one line 'interrupted', 130
