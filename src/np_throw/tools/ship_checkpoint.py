"""Make a trained checkpoint a shipped policy: ``python -m np_throw.tools.ship_checkpoint``.

    python -m np_throw.tools.ship_checkpoint --checkpoint runs/recipe_fixed/s2/best.pt \\
        --eval runs/recipe_fixed/s2/eval_0 runs/recipe_fixed/s2/eval_1 runs/recipe_fixed/s2/eval_2 \\
        --out checkpoints/cpu_seed2

Writes ``<out>.pt`` (the networks, the observation statistics and the run's config, without the
optimizer state and the random streams: it evaluates and plans, and ``--resume`` continues it with
a fresh Adam), ``<out>_config.yaml`` (the resolved config it was trained with) and
``<out>_eval.json`` (the given evaluations' summaries, which must be of this checkpoint).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch
import yaml

from np_throw.checkpoint import CheckpointError, read_checkpoint
from np_throw.cli import run_main

TRAINING_ONLY_KEYS = ("optim", "critic_optim", "rng")


def read_evaluation(path: Path, checkpoint: Path) -> dict[str, Any]:
    """The ``summary.json`` of an ``evaluate`` run (its folder or the file), checked to be of ``checkpoint``."""
    summary_path = path / "summary.json" if path.is_dir() else path
    if not summary_path.is_file():
        raise FileNotFoundError(f"{summary_path}: no evaluation summary (run np_throw.evaluate --out {path})")
    summary = json.loads(summary_path.read_text())
    of = str(summary.get("checkpoint", "")).split(" (")[0]
    if not of or Path(of).resolve() != checkpoint.resolve():
        raise ValueError(f"{summary_path}: evaluates {of or 'no named checkpoint'}, not {checkpoint}")
    return summary


def ship(checkpoint: Path, evaluations: list[Path], out: Path) -> dict[str, Path]:
    """Write the shipped policy, its config and its evaluations next to ``out``; the paths written."""
    ck = read_checkpoint(checkpoint)
    if not isinstance(ck["config"], dict):
        raise CheckpointError(f"{checkpoint}: its config is not a saved run config")
    summaries = [read_evaluation(p, checkpoint) for p in evaluations]
    kept = {k: v for k, v in ck.items() if k not in TRAINING_ONLY_KEYS}
    out.parent.mkdir(parents=True, exist_ok=True)
    paths = {"checkpoint": out.with_suffix(".pt"), "config": out.parent / f"{out.name}_config.yaml",
             "eval": out.parent / f"{out.name}_eval.json"}
    torch.save(kept, paths["checkpoint"])
    paths["config"].write_text(yaml.safe_dump(ck["config"], sort_keys=False))
    record = {"source": str(checkpoint), "iteration": ck.get("iteration"), "frames": ck.get("frames"),
              "training_wall_s": ck.get("wall"), "evaluations": summaries}
    paths["eval"].write_text(json.dumps(record, indent=2) + "\n")
    return paths


def main() -> None:
    """Ship a checkpoint and print what was written."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", type=Path, required=True, help="a run's best.pt or latest.pt")
    ap.add_argument("--eval", type=Path, nargs="*", default=[], help="evaluate --out folders of this checkpoint")
    ap.add_argument("--out", type=Path, required=True, help="e.g. checkpoints/cpu_seed1 (no suffix)")
    args = ap.parse_args()
    paths = ship(args.checkpoint, args.eval, args.out)
    for what, path in paths.items():
        print(f"{what:>10}: {path}")


if __name__ == "__main__":
    run_main(main)
