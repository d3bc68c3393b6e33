"""Plan a throw with a trained policy, check it is safe, and export it for the robot.

``python -m np_throw.plan --checkpoint PATH --target R Z --object PRESET|w=.. h=.. m=.. mu_s=.. mu_k=..
[--q0 Q.. | --candidates K] [--out DIR] [--force] [--plot PNG] [--video MP4|GIF] [overrides]``

The policy runs deterministically by recursive evaluation over its 64 steps (its own jerk
integrator state, never the simulator's) from each candidate initial configuration (given,
or K random level-tray ones), the throws are simulated, and each candidate's jerk is
upsampled to the 500 Hz command stream and put through the safety gate
(:mod:`np_throw.planning.safety`). The best safe, successful candidate (smallest crossing error) is
reported and, with ``--out``, exported: ``trajectory.csv``, ``trajectory.npz`` and
``summary.json``. Exit status 0 when a candidate passes the gate (and, with ``--out``, was
written), 1 when export is refused, 2 on bad input. ``--out``, ``--plot`` (a matplotlib format:
``.png``, ``.pdf``, ``.svg``...) and ``--video`` (``.mp4`` or ``.gif``, its writer and an offscreen
OpenGL context) are checked before anything is simulated; a picture that still cannot be written
after the plan is one ``error:`` line and exit 2 (the export, if any, stands).

Overrides: ``env.key=value`` change the checkpoint's environment (e.g.
``env.sim.timestep=0.002``), ``plan.key=value`` the planning settings
(``plan.safety.ee_speed_limit=4.5``); ``--config`` reads the ``plan:`` section of a YAML file
(default: the ``PlanConfig`` defaults, np_throw.planning.config).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from np_throw.cli import EXIT_BAD_INPUT, EXPECTED_ERRORS, bounded_int, run_main
from np_throw.config import check_sections, load_section, to_dict
from np_throw.envs.config import EnvConfig
from np_throw.paths import check_output_dir, check_output_file
from np_throw.planning.config import MAX_CANDIDATES, PlanConfig
from np_throw.planning.geometry import ClearanceTrace, ThrowGeometry
from np_throw.planning.objects import ObjectModel, parse_object
from np_throw.planning.safety import SafetyError, Violation, gate
from np_throw.planning.trajectory import upsample
from np_throw.rollout import Policy, run_episodes
from np_throw.ur5e import (
    SUMMARY_FILE,
    TRAJECTORY_FILES,
    Trajectory,
    file_sha256,
    joint_map,
    ur_to_planar,
    write_trajectory,
)


@dataclass
class Candidate:
    """One simulated throw from one initial configuration, with its robot stream and checks."""

    index: int
    q0: np.ndarray  # planar initial joints [3]
    target: np.ndarray  # (r_t, z_t)
    obj: np.ndarray  # true (mass, width, height, mu_s, mu_k)
    actions: np.ndarray  # normalized jerk [S, J]
    outcome: dict[str, Any]  # the env's outcome (frozen at the episode's end)
    sim_time: np.ndarray  # [Ts] s
    q_ref_sim: np.ndarray  # [Ts, 3] planar joint command the simulation tracked
    obj_pose: np.ndarray  # [Ts, 3] object x, z, pitch
    ee_speed_sim: np.ndarray  # [Ts] m/s
    failed: bool  # the simulation blew up (reset mid-episode)
    trajectory: Trajectory
    ee_speed_cmd: np.ndarray | None = None  # [T] m/s, kinematics of the commanded stream
    clearance: ClearanceTrace | None = None
    violations: list[Violation] = field(default_factory=list)
    assessed: bool = False

    @property
    def success(self) -> bool:
        """Predicted to succeed (and the simulation did not fail)."""
        return bool(self.outcome["success"]) and not self.failed

    @property
    def error(self) -> float:
        """Crossing error |x_c - r_t| (closest approach when it never crossed), m."""
        return float(self.outcome["error"])

    @property
    def safe(self) -> bool:
        """Assessed and no violation."""
        return self.assessed and not self.violations

    def throw_time(self, threshold: float) -> float:
        """Release time minus the first time a commanded joint speed exceeds ``threshold`` (s)."""
        if not self.outcome["released"]:
            return math.nan
        moving = (np.abs(self.trajectory.qd) > threshold).any(axis=1)
        start = float(self.trajectory.time[int(np.argmax(moving))]) if moving.any() else 0.0
        return float(self.outcome["release_time"]) - start

    def predicted(self, plan: PlanConfig) -> dict[str, Any]:
        """The predicted outcome (the ``predicted`` block of summary.json)."""
        o = self.outcome
        vel = [float(o["release_vel_x"]), float(o["release_vel_z"])]
        ee_cmd = float(self.ee_speed_cmd.max()) if self.ee_speed_cmd is not None else math.nan
        ee_sim = float(self.ee_speed_sim.max())
        clear = self.clearance.min() if self.clearance is not None else (math.nan, math.nan, "")
        return {
            "success": self.success,
            "crossed": bool(o["crossed"]),
            "crossing_x_m": float(o["cross_x"]) if o["crossed"] else None,
            "crossing_error_m": self.error,
            "released": bool(o["released"]),
            "release_time_s": float(o["release_time"]) if o["released"] else None,
            "release_velocity_m_s": vel if o["released"] else None,
            "release_speed_m_s": float(math.hypot(*vel)) if o["released"] else None,
            "num_releases": int(o["num_releases"]),
            "settle_time_s": float(o["settle_time_s"]) if o["released"] else None,  # np_throw.motion
            "settled": bool(o["settled"]),
            "rms_jerk_after_release": float(o["rms_jerk_after_release"]) if o["released"] else None,
            "rms_jerk_before_release": float(o["rms_jerk_before_release"]) if o["released"] else None,
            "max_ee_speed_m_s": max(ee_cmd, ee_sim) if not math.isnan(ee_cmd) else ee_sim,
            "max_ee_speed_commanded_m_s": ee_cmd,
            "max_ee_speed_simulated_m_s": ee_sim,
            "throw_time_s": self.throw_time(plan.motion_threshold),
            "min_clearance_m": clear[0],
            "min_clearance_time_s": clear[1],
            "min_clearance_pair": clear[2],
            "duration_s": float(self.trajectory.time[-1]),
            "max_abs_qd_rad_s": np.abs(self.trajectory.qd).max(axis=0).round(6).tolist(),
            "max_abs_qdd_rad_s2": np.abs(self.trajectory.qdd).max(axis=0).round(6).tolist(),
            "simulation_failed": self.failed,
        }


@dataclass
class PlanResult:
    """All candidates of one plan and the chosen one (None: every candidate was refused)."""

    candidates: list[Candidate]
    chosen: int | None
    env_cfg: EnvConfig
    plan_cfg: PlanConfig
    policy_path: Path
    obj: ObjectModel
    target: tuple[float, float]
    overrides: list[str]

    @property
    def best(self) -> Candidate:
        """The chosen candidate, else the one with the smallest error (for the report and pictures)."""
        if self.chosen is not None:
            return self.candidates[self.chosen]
        return min(self.candidates, key=lambda c: (not c.success, c.error))

    def config_hash(self) -> str:
        """Short sha256 of the resolved env and plan configs."""
        blob = json.dumps({"env": to_dict(self.env_cfg), "plan": to_dict(self.plan_cfg)}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def summary(self) -> dict[str, Any]:
        """summary.json: the predicted outcome and the metadata."""
        c = self.best
        return {
            "exported": self.chosen is not None,
            "predicted": c.predicted(self.plan_cfg),
            "violations": [v.as_dict() for v in c.violations],
            "target": {"r_m": self.target[0], "z_m": self.target[1]},
            "object": {"name": self.obj.name, "shape": self.obj.shape, "mass_kg": self.obj.mass,
                       "width_m": self.obj.width, "height_m": self.obj.height, "mu_s": self.obj.mu_s,
                       "mu_k": self.obj.mu_k, "mass_told_to_policy_kg": self.obj.observed_row()[0]},
            "initial_joints": {"planar_rad": c.q0.tolist(), "ur_rad": c.trajectory.q[0].tolist()},
            "policy": {"checkpoint": str(self.policy_path), "sha256": file_sha256(self.policy_path)[:16],
                       "overrides": self.overrides},
            "config_hash": self.config_hash(),
            "plan_config": to_dict(self.plan_cfg),
            "sim_timestep_s": self.env_cfg.sim.timestep,
            "robot_wrist": self.env_cfg.robot.wrist,  # the model's wrist: deploy checks the stream with it
            "candidates": {"tried": len(self.candidates), "chosen": c.index,
                           "predicted_success": sum(x.success for x in self.candidates),
                           "passed_gate": sum(x.safe for x in self.candidates)},
            "trajectory": {"rate_hz": c.trajectory.rate, "samples": len(c.trajectory),
                           "columns": "time, q_0..q_5, qd_0..qd_5 (UR order, s, rad, rad/s)"},
        }


def policy_overrides(plan: PlanConfig, obj: ObjectModel, overrides: list[str] | None) -> list[str]:
    """The env overrides a plan applies to the checkpoint: the object's shape, the physics
    step (``plan.sim_timestep``), then the user's ``env.*`` overrides (which win)."""
    out = [f"env.object.shape={obj.shape}"]
    if plan.sim_timestep is not None:
        out.append(f"env.sim.timestep={plan.sim_timestep}")
    return out + list(overrides or [])


def simulate(policy: Policy, targets: np.ndarray, objects: np.ndarray, objects_obs: np.ndarray,
             q0: np.ndarray | None, plan: PlanConfig, seed: int) -> list[Candidate]:
    """Run the policy once per row (targets [N, 2], objects [N, 5], q0 [N, 3] or None for
    random level-tray joints) and build each candidate's 500 Hz stream; no checks yet."""
    n = len(targets)
    env, actor = policy.make_env(n, seed)
    base = env.base_env
    base.record_substeps()
    init = {"target": torch.as_tensor(targets, dtype=torch.float64),
            "object": torch.as_tensor(objects, dtype=torch.float64),
            "object_obs": torch.as_tensor(objects_obs, dtype=torch.float64)}
    if q0 is not None:
        init["q0"] = torch.as_tensor(q0, dtype=torch.float64)
    actions: list[torch.Tensor] = []
    df = run_episodes(env, actor, init, actions=actions)
    acts = torch.stack(actions, 1).double().numpy()  # [N, S, J]
    q_init = base.initial_joints.numpy()
    trajs = upsample(q_init, acts, base.cfg, plan, base.active, df["brake_step"].to_numpy())
    log = base.substep_log()
    obj_pos, ee, q_ref, failed = log.obj_pos, log.ee_speed, log.q_ref, log.failed.any(1)
    t_sim = (np.arange(obj_pos.shape[1]) + 1) * base.dt
    rows = df.to_dict("records")
    return [Candidate(index=i, q0=q_init[i], target=np.asarray(targets[i], dtype=np.float64),
                      obj=np.asarray(objects[i], dtype=np.float64), actions=acts[i], outcome=rows[i],
                      sim_time=t_sim, q_ref_sim=q_ref[i], obj_pose=obj_pos[i], ee_speed_sim=ee[i],
                      failed=bool(failed[i]), trajectory=trajs[i]) for i in range(n)]


def assess(c: Candidate, geom: ThrowGeometry, plan: PlanConfig) -> list[Violation]:
    """Put candidate ``c`` through the safety gate (sets its speeds, clearance and violations)."""
    traj = c.trajectory
    q = ur_to_planar(traj.q, plan)
    qd = traj.qd[:, 1:4]
    c.ee_speed_cmd = geom.ee_speed(q, qd)
    geom.set_object(float(c.obj[1]), float(c.obj[2]))
    obj = np.stack([np.interp(traj.time, c.sim_time, c.obj_pose[:, k]) for k in range(3)], -1)
    until = float(c.outcome["release_time"]) if c.outcome["released"] else math.inf
    c.clearance = geom.clearance(traj.time, q, obj, object_until=until)
    c.violations = gate(traj, plan.safety, ee_speeds={"commanded": (traj.time, c.ee_speed_cmd),
                                                      "simulated": (c.sim_time, c.ee_speed_sim)},
                        clearance=c.clearance, success=c.success, error=c.error, crossed=bool(c.outcome["crossed"]))
    if c.failed:
        c.violations.append(Violation("success", "the simulation failed numerically", c.error, 0.0, math.nan))
    c.assessed = True
    return c.violations


def choose(candidates: list[Candidate], geom: ThrowGeometry, plan: PlanConfig, progress: bool = False) -> int | None:
    """Assess candidates in order of preference (predicted success, then crossing error) and
    return the index of the first that passes the gate; every candidate ends up assessed."""
    order = sorted(range(len(candidates)), key=lambda i: (not candidates[i].success, candidates[i].error))
    chosen = None
    for i in tqdm(order, desc="safety gate", unit="cand", disable=not progress):
        if not assess(candidates[i], geom, plan) and chosen is None:
            chosen = i
    return chosen


def plan_throw(checkpoint: str | Path, target: tuple[float, float], obj: ObjectModel,
               q0: np.ndarray | None = None, plan: PlanConfig | None = None,
               overrides: list[str] | None = None, progress: bool = False) -> PlanResult:
    """Plan a throw of ``obj`` to ``target`` (r, z in m) from planar joints ``q0`` [3] or from
    ``plan.candidates`` random level-tray configurations; returns every candidate, checked."""
    plan = (plan or PlanConfig()).validate()
    r, z = (float(v) for v in target)
    if not (math.isfinite(r) and math.isfinite(z) and r > 0 and z >= 0):
        raise ValueError(f"--target: need R > 0 and Z >= 0 (m), got {target}")
    ov = policy_overrides(plan, obj, overrides)
    policy = Policy(checkpoint, ov)
    plan = plan.for_wrist(policy.cfg.env.robot.wrist)  # the joint map of the policy's own model
    n = 1 if q0 is not None else plan.candidates
    q0s = None if q0 is None else np.asarray(q0, dtype=np.float64).reshape(1, 3)
    cands = simulate(policy, np.tile([r, z], (n, 1)), np.tile(obj.true_row(), (n, 1)),
                     np.tile(obj.observed_row(), (n, 1)), q0s, plan, plan.seed)
    geom = ThrowGeometry(policy.cfg.env, plan.clearance_pairs)
    chosen = choose(cands, geom, plan, progress)
    return PlanResult(candidates=cands, chosen=chosen, env_cfg=policy.cfg.env, plan_cfg=plan,
                      policy_path=policy.path, obj=obj, target=(r, z), overrides=ov)


def export(result: PlanResult, out: str | Path) -> dict[str, Path]:
    """Write trajectory.csv, trajectory.npz and, last, summary.json of the chosen candidate, which
    seals them with their sha256 (``deploy`` streams only a file whose hash it holds); raise
    SafetyError (listing the violations of the best candidate) when none passed the gate."""
    if result.chosen is None:
        raise SafetyError(result.best.violations)
    out = Path(out)
    (out / SUMMARY_FILE).unlink(missing_ok=True)  # unseal an earlier export before its files change
    csv, npz = write_trajectory(result.candidates[result.chosen].trajectory, out)
    summary = result.summary()
    summary["trajectory"]["sha256"] = {p.name: file_sha256(p) for p in (csv, npz)}
    summ = _write_json(out / SUMMARY_FILE, summary)
    return {"csv": csv, "npz": npz, "summary": summ}


def withdraw(result: PlanResult, out: str | Path) -> Path:
    """After a refused plan: ``summary.json`` says so (written first), then any earlier export in
    ``out`` is removed, so that nothing deployable is left there."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summ = _write_json(out / SUMMARY_FILE, result.summary())
    for name in TRAJECTORY_FILES:
        (out / name).unlink(missing_ok=True)
    return summ


def _write_json(path: Path, data: dict[str, Any]) -> Path:
    """Write ``data`` to ``path`` atomically (a temporary file, then a rename)."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=float))
    os.replace(tmp, path)
    return path


def parse_q0(values: list[float] | None, plan: PlanConfig) -> np.ndarray | None:
    """``--q0``: 3 planar (sim) angles or 6 UR angles (rad) -> planar [3]."""
    if values is None:
        return None
    v = np.asarray(values, dtype=np.float64)
    if not np.isfinite(v).all():
        raise ValueError(f"--q0: values must be finite, got {values}")
    if len(v) == 3:
        return v
    if len(v) == 6:
        held, want = v[[0, 4, 5]], joint_map(plan)[1]
        if not np.allclose(held, want, atol=1e-3):
            raise ValueError(f"--q0: base, wrist_2, wrist_3 must be at plan.ur_held {want.tolist()}, "
                             f"got {held.tolist()}")
        return ur_to_planar(v, plan)
    raise ValueError(f"--q0: expected 3 planar or 6 UR joint angles, got {len(v)}")


def _report(result: PlanResult) -> str:
    c = result.best
    p = c.predicted(result.plan_cfg)
    n = len(result.candidates)
    lines = [f"{n} candidate(s): {sum(x.success for x in result.candidates)} predicted to succeed, "
             f"{sum(x.safe for x in result.candidates)} pass the safety gate"]
    lines.append(f"{'chosen' if result.chosen is not None else 'best (refused)'}: candidate {c.index}, "
                 f"q0 = {np.round(c.q0, 3).tolist()} (planar), success {p['success']}, "
                 f"crossing error {p['crossing_error_m']:.3f} m")
    if p["released"]:
        lines.append(f"  release at {p['release_time_s']:.3f} s with {p['release_speed_m_s']:.2f} m/s "
                     f"(vx {p['release_velocity_m_s'][0]:.2f}, vz {p['release_velocity_m_s'][1]:.2f}); "
                     f"throw time {p['throw_time_s']:.3f} s")
        lines.append(f"  after the release: at rest after {p['settle_time_s']:.2f} s"
                     f"{'' if p['settled'] else ' (still moving at the end of the policy steps)'}; RMS jerk "
                     f"{p['rms_jerk_after_release']:.1f} rad/s^3 from 0.3 s after it, "
                     f"{p['rms_jerk_before_release']:.1f} before it")
    lines.append(f"  max end-effector speed {p['max_ee_speed_m_s']:.2f} m/s (commanded "
                 f"{p['max_ee_speed_commanded_m_s']:.2f}, simulated {p['max_ee_speed_simulated_m_s']:.2f}); "
                 f"min clearance {p['min_clearance_m']:.3f} m ({p['min_clearance_pair']} at "
                 f"{p['min_clearance_time_s']:.3f} s)")
    if result.chosen is None:
        counts: dict[str, int] = {}
        for x in result.candidates:
            for lim in {v.limit for v in x.violations}:
                counts[lim] = counts.get(lim, 0) + 1
        lines.append("refusals over all candidates: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    return "\n".join(lines)


def check_outputs(args: argparse.Namespace) -> None:
    """``--out``, ``--plot`` and ``--video`` checked before anything is simulated: a directory that
    can be made and written, a figure and a video of a kind the writers support, none of them an
    input (the checkpoint, ``--config``) or the export; raises ValueError or RenderError."""
    inputs = [args.checkpoint, *([args.config] if args.config else [])]
    if args.out is not None:
        check_output_dir(args.out, "--out")
        inputs += [args.out / name for name in (*TRAJECTORY_FILES, SUMMARY_FILE)]
    if args.plot is not None:
        from np_throw.planning.throw_figure import figure_suffixes

        check_output_file(args.plot, "--plot", figure_suffixes(), protect=inputs)
    if args.video is not None:
        from np_throw.planning.render import VIDEO_SUFFIXES, check_video

        check_output_file(args.video, "--video", VIDEO_SUFFIXES, protect=inputs)
        if args.plot is not None and args.plot.resolve() == args.video.resolve():
            raise ValueError(f"--video {args.video}: is also --plot (give two files)")
        check_video(args.video)


def draw(result: PlanResult, args: argparse.Namespace) -> bool:
    """The figure and the video of ``result`` (as asked for); False when one could not be written
    (said in one ``error:`` line each)."""
    from np_throw.planning.render import RenderError

    ok = True
    for flag, path in (("--plot", args.plot), ("--video", args.video)):
        if path is None:
            continue
        try:
            if flag == "--plot":
                from np_throw.planning.throw_figure import plot_throw

                print(f"wrote {plot_throw(result, path)}")
            else:
                from np_throw.planning.render import render_throw

                print(f"wrote {render_throw(result, path)}")
        except (RenderError, *EXPECTED_ERRORS) as err:
            print(f"error: {flag} {path}: not written ({str(err).splitlines()[0] if str(err) else err!r})",
                  file=sys.stderr)
            ok = False
    return ok


def main(argv: list[str] | None = None) -> int:
    """Command line; returns the exit status."""
    p = argparse.ArgumentParser(prog="python -m np_throw.plan", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--target", type=float, nargs=2, metavar=("R", "Z"), required=True, help="target (m)")
    p.add_argument("--object", nargs="+", required=True, metavar="SPEC",
                   help="preset name or w=.. h=.. m=.. mu_s=.. mu_k=.. [shape=cylinder]")
    p.add_argument("--q0", type=float, nargs="+", default=None,
                   help="initial joints: 3 planar (sim) or 6 UR angles (rad); default: --candidates random")
    p.add_argument("--candidates", type=bounded_int(1, MAX_CANDIDATES), default=None,
                   help="random level-tray configurations (plan.candidates)")
    p.add_argument("--seed", type=int, default=None, help="seed of the candidates (plan.seed)")
    p.add_argument("--ee-speed-limit", type=float, default=None, help="m/s (plan.safety.ee_speed_limit)")
    p.add_argument("--force", action="store_true", help="export even when not predicted to succeed")
    p.add_argument("--out", type=Path, default=None, help="export directory")
    p.add_argument("--plot", type=Path, default=None, help="figure of the throw (.png, .pdf, .svg, ...)")
    p.add_argument("--video", type=Path, default=None, help="offscreen rendering (.mp4 or .gif)")
    p.add_argument("--config", default=None, help="YAML with a plan: section (default: the PlanConfig defaults)")
    p.add_argument("overrides", nargs="*", help="env.key=value (checkpoint env) or plan.key=value")
    args = p.parse_args(argv)
    env_ov = [o for o in args.overrides if o.startswith("env.")]
    plan_ov = [o for o in args.overrides if not o.startswith("env.")]
    for flag, key in ((args.candidates, "candidates"), (args.seed, "seed"),
                      (args.ee_speed_limit, "safety.ee_speed_limit")):
        if flag is not None:
            plan_ov.append(f"plan.{key}={flag}")
    if args.force:
        plan_ov.append("plan.safety.require_success=false")
    from np_throw.planning.render import RenderError

    try:
        check_sections(args.overrides, ("env", "plan"), "plan")
        plan = load_section(PlanConfig, "plan", args.config, plan_ov)
        check_outputs(args)  # before the minutes of simulation, so that a bad path cannot waste them
        plan = plan.for_wrist(Policy(args.checkpoint, env_ov).cfg.env.robot.wrist)
        obj = parse_object(args.object)
        q0 = parse_q0(args.q0, plan)
        result = plan_throw(args.checkpoint, tuple(args.target), obj, q0, plan, env_ov, progress=sys.stderr.isatty())
        print(_report(result))
        if args.out is not None:  # before the pictures, so that a failing picture cannot keep an old export
            if result.chosen is None:
                print(f"wrote {withdraw(result, args.out)} (not exported; no trajectory left in {args.out})",
                      file=sys.stderr)
            else:
                print("wrote " + ", ".join(str(v) for v in export(result, args.out).values()))
    except (RenderError, *EXPECTED_ERRORS) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    drawn = draw(result, args)
    if result.chosen is None:
        print(str(SafetyError(result.best.violations)), file=sys.stderr)
        return 1
    return 0 if drawn else EXIT_BAD_INPUT


if __name__ == "__main__":
    run_main(lambda: sys.exit(main()))  # Ctrl-C: one line 'interrupted', 130
