"""``python -m np_throw.study NAME --checkpoint CKPT --out DIR``: see :mod:`np_throw.study`."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import pandas as pd

from np_throw.cli import MAX_CONFIGS, MAX_ENVS, bounded_int, int_list, run_main
from np_throw.paths import check_output_dir, check_output_file
from np_throw.rollout import Policy
from np_throw.study import __doc__ as STUDY_DOC
from np_throw.study import generalization, performance, sensitivity, transfer, uncertainty
from np_throw.study.cells import run_cells

STUDIES = {"performance": performance, "generalization": generalization, "sensitivity": sensitivity,
           "uncertainty": uncertainty, "transfer": transfer}
MULTI = ("uncertainty",)  # the studies that compare several checkpoints
# (configurations per cell and seed, seeds): the paper's 3 x 4096 for performance; one seed of the
# others keeps each study to minutes on 2 cores
DEFAULTS = {"performance": (4096, [0, 1, 2]), "generalization": (512, [0]), "sensitivity": (2048, [0]),
            "uncertainty": (1024, [0]), "transfer": (1024, [0])}


def main(argv: list[str] | None = None) -> dict:
    """Run one study; write DIR/<name>.csv, .png, .md, .json and print the markdown."""
    p = argparse.ArgumentParser(prog="python -m np_throw.study",
                                description=STUDY_DOC, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=sorted(STUDIES))
    p.add_argument("--checkpoint", type=Path, action="append", required=True,
                   help="the policy; uncertainty takes several (--checkpoint A --checkpoint B ...)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--num-configs", type=bounded_int(1, MAX_CONFIGS), default=None,
                   help="configurations per cell and seed (default: performance 4096, generalization 512, "
                        "sensitivity 2048, uncertainty 1024)")
    p.add_argument("--seeds", type=int_list, default=None,
                   help="comma-separated, e.g. 0,1,2 (default: performance 0,1,2, the others 0)")
    p.add_argument("--batch", type=bounded_int(1, MAX_ENVS), default=2048, help="simulations per batched env")
    p.add_argument("--no-progress", action="store_true")
    t = p.add_argument_group("transfer")
    t.add_argument("--model", type=Path, default=None, help="the identified model.yaml (sysid diagnose)")
    t.add_argument("--finetuned", type=Path, default=None,
                   help="the policy fine-tuned under --model (train.init_from), evaluated beside it")
    t.add_argument("--target", type=float, nargs=2, default=[2.5, 0.15], metavar=("R", "Z"),
                   help="the planned throw's target (m), default 2.5 0.15")
    t.add_argument("--object", default="wood_block", help="the planned throw's object (a plan preset)")
    p.add_argument("overrides", nargs="*", help="env.key=value, e.g. env.sim.timestep=0.001")
    args = p.parse_intermixed_args(argv)  # overrides before, between or after the options
    if len(args.checkpoint) > 1 and args.name not in MULTI:
        p.error(f"{args.name} studies one --checkpoint (several: {', '.join(MULTI)})")
    if (args.name == "transfer") != (args.model is not None):
        p.error("--model is the transfer study's (and it needs one)")
    if args.finetuned is not None and args.name != "transfer":
        p.error("--finetuned is the transfer study's")
    check_output_dir(args.out, "--out")
    for suffix in (".csv", ".png", ".md", ".json"):  # before the minutes of simulation
        check_output_file(args.out / f"{args.name}{suffix}", "--out", protect=args.checkpoint)
    study = STUDIES[args.name]
    n = args.num_configs or DEFAULTS[args.name][0]
    args.seeds = args.seeds or DEFAULTS[args.name][1]
    t0 = time.perf_counter()
    if args.name == "transfer":
        return run_transfer(args, n, t0)
    cells = study.cells()
    parts = []
    for ck in args.checkpoint:
        part = run_cells(ck, cells, n, args.seeds, args.batch, args.overrides, progress=not args.no_progress)
        if args.name in MULTI:
            name = study.label(Policy(ck).cfg.env)
            part.insert(0, "policy", name if all(q["policy"].iloc[0] != name for q in parts) else f"{name} ({ck})")
        parts.append(part)
    df = pd.concat(parts, ignore_index=True)
    cfg = Policy(args.checkpoint[0], args.overrides).cfg.env
    rows, fig, text, summary = study.outputs(df, cfg, args.seeds)
    wall = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    rows.to_csv(args.out / f"{args.name}.csv", index=False)
    fig.savefig(args.out / f"{args.name}.png", dpi=110)
    text += (f"\n`python -m np_throw.study {args.name}{''.join(f' --checkpoint {c}' for c in args.checkpoint)} "
             f"--num-configs {n} "
             f"--seeds {','.join(map(str, args.seeds))}{''.join(' ' + o for o in args.overrides)}`: "
             f"{len(df)} episodes in {wall:.0f} s.\n")
    (args.out / f"{args.name}.md").write_text(text)
    summary = {"study": args.name, "checkpoint": ", ".join(map(str, args.checkpoint)), "episodes": len(df),
               "seeds": args.seeds, "num_configs": n, "wall_s": round(wall, 1), **summary}
    (args.out / f"{args.name}.json").write_text(json.dumps(summary, indent=2))
    print(text)
    return summary


def run_transfer(args: argparse.Namespace, n: int, t0: float) -> dict:
    """The transfer study (np_throw.study.transfer): evaluation, planned throws, outputs."""
    models = {"nominal": transfer.nominal_overrides(args.checkpoint[0]),
              "identified": transfer.identified_overrides(args.model)}
    policies = {"policy": args.checkpoint[0], **({"fine-tuned": args.finetuned} if args.finetuned else {})}
    target = (float(args.target[0]), float(args.target[1]))
    ev = transfer.evaluation(policies, models, n, args.seeds, args.batch, not args.no_progress, args.overrides)
    throws, cands = transfer.planned_throws(policies, models, target, args.object, args.overrides)
    pl = transfer.plan_rows(throws, target)
    fig = transfer.figure(ev, throws, target)
    text, summary = transfer.text(ev, pl, cands, target, args.object)
    wall = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    pd.concat([ev, pl], ignore_index=True).to_csv(args.out / "transfer.csv", index=False)
    fig.savefig(args.out / "transfer.png", dpi=110)
    cmd = (f"python -m np_throw.study transfer --checkpoint {args.checkpoint[0]} --model {args.model}"
           + (f" --finetuned {args.finetuned}" if args.finetuned else "")
           + f" --num-configs {n} --seeds {','.join(map(str, args.seeds))} --target {target[0]} {target[1]}"
           f" --object {args.object}")
    text += f"\n`{cmd}`: {int(ev['episodes'].sum())} episodes and {len(throws)} plans in {wall:.0f} s.\n"
    (args.out / "transfer.md").write_text(text)
    summary = {"study": "transfer", "checkpoint": str(args.checkpoint[0]), "model": str(args.model),
               "finetuned": None if args.finetuned is None else str(args.finetuned), "num_configs": n,
               "seeds": args.seeds, "wall_s": round(wall, 1), **summary}
    (args.out / "transfer.json").write_text(json.dumps(summary, indent=2))
    print(text)
    return summary


if __name__ == "__main__":
    run_main(main)
