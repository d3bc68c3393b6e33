"""``python -m np_throw.sysid {excite,fit,diagnose,diagnose-throws}`` (see docs/sysid.md)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from np_throw.cli import EXPECTED_ERRORS, run_main
from np_throw.config import load_section
from np_throw.envs.config import PLANAR_JOINTS
from np_throw.paths import check_output_dir, check_output_file
from np_throw.planning.config import PlanConfig
from np_throw.sysid.config import SysidRun, load_sysid_run
from np_throw.sysid.logs import LogError, RobotLog, read_log, write_hardware_log
from np_throw.ur5e import TRAJECTORY_COLUMNS, file_sha256


def parse_inject(items: list[str]) -> list[dict]:
    """``NAME:param=v[,v,v];param2=..`` strings -> ``robot.effects`` entries, each checked against
    the effect library (known effect and parameters, numbers within bounds, not all at the
    null values that change nothing); errors name the spec and the field."""
    from np_throw.envs.effects import EFFECTS

    out = []
    for item in items:
        name, _, rest = (s.strip() for s in item.partition(":"))
        if not name:
            raise ValueError(f"--inject {item!r}: no effect name; expected NAME:param=value, e.g. delay:delay=0.03")
        if name not in EFFECTS:
            raise ValueError(f"--inject {item!r}: unknown effect {name!r}; the library has {sorted(EFFECTS)}")
        cls = EFFECTS[name]
        params: dict = {}
        for part in filter(None, (x.strip() for x in rest.split(";"))):
            key, eq, val = (x.strip() for x in part.partition("="))
            if not eq or not key:
                raise ValueError(f"--inject {item!r}: {part!r} is not param=value")
            if key not in {prm.name for prm in cls.params}:
                raise ValueError(f"--inject {item!r}: effect {name!r} has no parameter {key!r}; expected "
                                 f"{[prm.name for prm in cls.params]}")
            if key in params:
                raise ValueError(f"--inject {item!r}: {key} given twice")
            try:
                vals = [float(v) for v in val.split(",")]
            except ValueError:
                raise ValueError(f"--inject {item!r}: {key} = {val!r} is not a number "
                                 "(or comma-separated numbers, one per joint)") from None
            if not all(math.isfinite(v) for v in vals):
                raise ValueError(f"--inject {item!r}: {key} = {val!r} is not finite")
            params[key] = vals if len(vals) > 1 else vals[0]
        try:
            vec = cls.from_dict(params, len(PLANAR_JOINTS))
        except ValueError as err:
            raise ValueError(f"--inject {item!r}: {err}") from None
        if np.array_equal(vec, cls.null(len(PLANAR_JOINTS))):
            raise ValueError(f"--inject {item!r}: every parameter of {name!r} at its null value injects nothing; "
                             f"give one, e.g. {name}:{cls.params[0].name}=<value>")
        out.append({"name": name, "params": params})
    return out


def _read_logs(paths: list[str], cfg: SysidRun) -> tuple[list[RobotLog], list[dict]]:
    """The logs of ``paths`` (files, or directories of CSVs) through the quality check
    (``np_throw.sysid.quality``: one line per affected log) and its report per log; says which
    directories held none and refuses a log given twice (it would be both training and held-out
    data) or one whose measured joints do not follow their commands."""
    from np_throw.sysid.quality import check_logs

    files: list[Path] = []
    for p in paths:
        path = Path(p)
        if path.is_dir():
            found = sorted(path.glob("*.csv"))
            if not found:
                print(f"skipped {path}: no CSV files in it", file=sys.stderr)
            files += found
        else:
            files.append(path)
    if not files:
        raise LogError(f"no CSV files in {paths}")
    seen: dict[str, Path] = {}
    for f in files:
        if not f.is_file():
            continue  # read_log names it
        key = file_sha256(f)
        if key in seen:
            raise LogError(f"{f}: the same log as {seen[key]} (given twice, it would count as training and "
                           "held-out data)")
        seen[key] = f
    logs, reports = check_logs([read_log(f, strict=False) for f in files], cfg.sysid.quality)
    for r in reports:
        if r.affected:
            print(r.line())
    return logs, [r.as_dict() for r in reports]


def _inputs(args: argparse.Namespace, files: list[Path] | None = None) -> list[Path]:
    """The files a command reads (its config files and ``files``): never written over."""
    return [Path(p) for p in (args.config, args.plan_config) if p] + list(files or [])


def _check_outputs(args: argparse.Namespace, names: list[str], inputs: list[Path]) -> Path:
    """``--out`` and the files ``names`` the command will write there, checked before any work
    (np_throw.paths): a directory that can take them, none of them an input."""
    out = check_output_dir(args.out, "--out")
    for n in names:
        check_output_file(out / n, "--out", protect=inputs)
    return out


def cmd_excite(args: argparse.Namespace, cfg: SysidRun) -> None:
    """Write excitation command streams (and simulated hardware logs)."""
    from np_throw.envs.effects import parse_effects
    from np_throw.sysid.arm import ArmSim
    from np_throw.sysid.excite import excitation, simulate_logs

    if args.inject and not args.simulate:
        raise ValueError(f"--inject {args.inject[0]!r} needs --simulate: the effects go into simulated logs, "
                         "and without --simulate none are written")
    injected = parse_effects(parse_inject(args.inject), len(PLANAR_JOINTS)) if args.simulate else []
    n = cfg.sysid.excite.num_trajectories
    names = [f"excite_{i:02d}.csv" for i in range(n)]
    if args.simulate:
        names += [f"logs/log_{i:02d}.csv" for i in range(n)]
    out = _check_outputs(args, names, _inputs(args))
    out.mkdir(parents=True, exist_ok=True)
    plan = args.plan
    sim = ArmSim(cfg.env)
    streams = excitation(cfg.env, cfg.sysid.excite, sim)
    for i, s in enumerate(streams):
        q, qd, _, _ = s.ur(plan)
        data = np.column_stack([s.time, q, qd])
        header = ",".join(TRAJECTORY_COLUMNS)
        np.savetxt(out / f"excite_{i:02d}.csv", data, delimiter=",", header=header, comments="", fmt="%.9g")
    print(f"wrote {len(streams)} excitation trajectories ({cfg.sysid.excite.duration} s at "
          f"{cfg.sysid.excite.rate:g} Hz) to {out}")
    if args.simulate:
        (out / "logs").mkdir(exist_ok=True)
        logs = simulate_logs(streams, sim, cfg.sysid.synthetic, [(e, p[None]) for e, p in injected],
                             names=[str(out / "logs" / f"log_{i:02d}.csv") for i in range(len(streams))], plan=plan)
        for log in logs:
            write_hardware_log(log.path, log)
        what = ", ".join(e.name for e, _ in injected) or "no injected effect"
        print(f"simulated them ({what}) and wrote {len(logs)} hardware-layout logs at "
              f"{cfg.sysid.synthetic.log_rate:g} Hz to {out / 'logs'}")


def cmd_fit(args: argparse.Namespace, cfg: SysidRun) -> None:
    """The paper's stiffness / damping identification."""
    from np_throw.sysid.gains import fit_gains, identified_config

    logs, checked = _read_logs(args.measured, cfg)
    out = _check_outputs(args, ["model.yaml", "fit.json"], _inputs(args, [Path(r["file"]) for r in checked]))
    t0 = time.time()
    fit = fit_gains(logs, cfg, args.plan)
    out.mkdir(parents=True, exist_ok=True)
    new = identified_config(cfg, fit)
    with (out / "model.yaml").open("w") as fh:
        fh.write("# Identified actuator model written by np_throw.sysid fit; load with --config\n")
        yaml.safe_dump(new.to_dict(), fh, sort_keys=False)
    result = {"stiffness": fit.stiffness, "damping": fit.damping, "joints": list(PLANAR_JOINTS),
              "stiffness_before": list(cfg.env.robot.stiffness), "damping_before": list(cfg.env.robot.damping),
              "gap_before": fit.gap_before.as_dict(), "gap_after": fit.gap_after.as_dict(),
              "method": "batched random search then box-bounded Levenberg-Marquardt", "seconds": time.time() - t0,
              "logs": checked}
    (out / "fit.json").write_text(json.dumps(result, indent=2))
    print(f"identified on {len(logs)} logs in {result['seconds']:.0f} s:")
    for j, name in enumerate(PLANAR_JOINTS):
        print(f"  {name:14s} stiffness {cfg.env.robot.stiffness[j]:9.1f} -> {fit.stiffness[j]:9.1f}   "
              f"damping {cfg.env.robot.damping[j]:8.1f} -> {fit.damping[j]:8.1f}")
    b, a = fit.gap_before, fit.gap_after
    print(f"gap: position {b.pos_rms:.2e} -> {a.pos_rms:.2e} rad, velocity {b.vel_rms:.2e} -> {a.vel_rms:.2e} rad/s")
    print(f"wrote {out / 'model.yaml'} and {out / 'fit.json'}")


def cmd_diagnose(args: argparse.Namespace, cfg: SysidRun) -> None:
    """Find, name and fix the missing arm effect."""
    from np_throw.sysid.diagnose import diagnose, summary_text, write_outputs

    logs, checked = _read_logs(args.measured, cfg)
    _check_outputs(args, ["report.json", "model.yaml", "fit_joints.png", "residuals.png", "actuator_model.npz"],
                   _inputs(args, [Path(r["file"]) for r in checked]))
    t0 = time.time()
    d = diagnose(logs, cfg, progress=not args.quiet, plan=args.plan)
    rep = write_outputs(d, cfg, args.out)
    rep["seconds"] = time.time() - t0
    rep["logs"] = checked
    (Path(args.out) / "report.json").write_text(json.dumps(rep, indent=2))
    print(summary_text(rep))
    print(f"{len(logs)} logs in {rep['seconds']:.0f} s; wrote {args.out}/report.json, model.yaml, "
          "fit_joints.png, residuals.png")


def cmd_diagnose_throws(args: argparse.Namespace, cfg: SysidRun) -> None:
    """Find, name and fix the missing object effect."""
    from np_throw.sysid.throws import diagnose_throws, read_throws, throws_summary

    checked: list[dict] = []  # the quality check's entry per throw
    rows = [t for path in args.measured for t in read_throws(path, args.plan, cfg.env, checked)]
    dropped = [c for c in checked if c["action"] != "kept"]
    for c in dropped:
        print(f"{c['file']}:{c['line']}: {c['found']} -> {c['action']}")
    if len(rows) < 2:
        raise LogError(f"{len(rows)} usable throws in {args.measured} (need 2: one to fit, one to score)"
                       + (f"; {len(dropped)} dropped" if dropped else ""))
    _check_outputs(args, ["report.json", "model.yaml", "throws.png"],
                   _inputs(args, [Path(p) for p in args.measured] + [Path(t.trajectory) for t in rows if t.trajectory]))
    t0 = time.time()
    rep = diagnose_throws(rows, cfg, args.out, progress=not args.quiet)
    rep["seconds"] = time.time() - t0
    rep["logs"] = checked
    (Path(args.out) / "report.json").write_text(json.dumps(rep, indent=2))
    print(throws_summary(rep))
    print(f"{len(rows)} throws in {rep['seconds']:.0f} s; wrote {args.out}/report.json, model.yaml, throws.png")


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(prog="python -m np_throw.sysid", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", default=None, help="YAML config (env, sysid sections); default configs/paper.yaml")
        p.add_argument("--out", required=True, help="output directory")
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        p.add_argument("--plan-config", default=None,
                       help="YAML with a plan: section for the UR <-> model joint map (default: env.robot.wrist's)")
        p.add_argument("overrides", nargs="*", help="section.key=value, e.g. sysid.holdout=0.5 or "
                       "plan.ur_offset=[0,0,0]")

    p = sub.add_parser("excite", help="minimum-jerk excitation trajectories (500 Hz command streams)")
    common(p)
    p.add_argument("--simulate", action="store_true", help="also simulate them into hardware-layout logs")
    p.add_argument("--inject", action="append", default=[],
                   help="with --simulate: an effect the logs get, e.g. delay:delay=0.03 or "
                        "coulomb_friction:coulomb=10,10,3")
    for name, helptext in (("fit", "identify actuator stiffness and damping (the paper's method)"),
                           ("diagnose", "find, name and fix the effect the arm model misses"),
                           ("diagnose-throws", "find, name and fix the effect the object model misses")):
        p = sub.add_parser(name, help=helptext)
        common(p)
        p.add_argument("--measured", nargs="+", required=True,
                       help="logs (hardware layout or project CSV) or directories of them" if name != "diagnose-throws"
                       else "CSV of executed throws (see docs/sysid.md)")
    args = ap.parse_args(argv)
    try:
        cfg = load_sysid_run(args.config, [o for o in args.overrides if not o.startswith("plan.")])
        args.plan = load_section(PlanConfig, "plan", args.plan_config,
                                 [o for o in args.overrides if o.startswith("plan.")]).for_wrist(cfg.env.robot.wrist)
        {"excite": cmd_excite, "fit": cmd_fit, "diagnose": cmd_diagnose,
         "diagnose-throws": cmd_diagnose_throws}[args.command](args, cfg)
    except (LogError, *EXPECTED_ERRORS) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    run_main(main)  # Ctrl-C: one line 'interrupted', 130
