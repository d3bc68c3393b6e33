"""Evaluate a policy: ``python -m np_throw.evaluate --checkpoint PATH --num-configs 4096 --seed S --out DIR``.

The deterministic policy (the Gaussian's mean, clipped by the env) runs one 64-step episode on
each of ``--num-configs`` fresh configurations from the Table I ranges of the checkpoint's
config (``env.*`` overrides change them), or on the rows of ``--configs CSV`` (columns
q1 q2 q3 r_t z_t mass width height mu_s mu_k, and optionally the observed *_obs fields), at the
physics step of the run's own evaluations (``train.eval_timestep``; ``env.sim.timestep=...`` sets
another). The observation normalization is frozen at its trained statistics; after an episode's end the
arm brakes, as a planned stream does. Writes ``DIR/summary.json`` and ``DIR/episodes.csv`` (one
row per configuration: its parameters, outcome and arm motion, ``np_throw.motion``: settle time
after the release, RMS commanded jerk before and after it) and prints a short summary, with the
success in four bands of target distance and of elevation (``summary.json["bands"]``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from np_throw.cli import EXPECTED_ERRORS, MAX_CONFIGS, MAX_ENVS, bounded_int, fail, run_main
from np_throw.envs.config import EnvConfig
from np_throw.motion import motion_summary
from np_throw.paths import check_output_dir, check_output_file
from np_throw.rollout import Policy, config_init, frozen_env, read_configs, run_episodes, sample_table


class FixedConfigsEval:
    """Deterministic success of a policy under training on one fixed set of configurations.

    The configurations are sampled once from ``cfg``'s ranges and kept in ``path`` (CSV, the
    ``--configs`` format), so every evaluation of a run, also after ``--resume``, sees the same
    ones, and ``evaluate --configs path`` repeats any of them from a checkpoint.
    """

    def __init__(self, cfg: EnvConfig, num_configs: int, seed: int, path: Path):
        self.cfg, self.seed, self.path = cfg, seed, Path(path)
        if not self.path.is_file():
            sample_table(cfg, num_configs, seed).to_csv(self.path, index=False)
        self.table = read_configs(self.path)

    def __call__(self, actor: Any, vecnorm: dict[str, Any] | None) -> dict[str, float]:
        """``summarize`` of one deterministic episode per configuration, with the observation
        normalization frozen at ``vecnorm``."""
        env = frozen_env(self.cfg, len(self.table), self.seed, vecnorm)
        return summarize(run_episodes(env, actor, config_init(self.table)))


def summarize(df: pd.DataFrame) -> dict[str, float]:
    """The numbers summary.json holds."""
    released = df[df["released"]]
    return {
        "success_rate": float(df["success"].mean()),
        "num_configs": int(len(df)),
        "mean_error_m": float(df["error"].clip(upper=10.0).mean()),
        "median_error_m": float(df["error"].median()),
        "crossed_rate": float(df["crossed"].mean()),
        "arm_hit_rate": float(df["arm_hit"].mean()),
        "mean_max_ee_speed": float(df["max_ee_speed"].mean()),
        "mean_release_time_s": float(released["release_time"].mean()) if len(released) else math.nan,
        "mean_release_speed": float((released["release_vel_x"] ** 2 + released["release_vel_z"] ** 2).pow(0.5).mean())
        if len(released) else math.nan,
        **motion_summary(df),
    }


BANDS = 4  # equal bands of the target distance and elevation ranges in summary.json["bands"]


def band_success(df: pd.DataFrame, cfg: EnvConfig, bands: int = BANDS) -> dict[str, list[dict[str, Any]]]:
    """Success per band of target distance (``r_t`` over ``env.target.r``) and elevation (``z_t``
    over ``env.target.z``): ``bands`` equal bands each, the last one closed; a band with no
    configuration has a NaN rate (e.g. ``--configs`` rows outside the config's ranges count nowhere)."""
    out: dict[str, list[dict[str, Any]]] = {}
    for key, col, (lo, hi) in (("distance_m", "r_t", cfg.target.r), ("elevation_m", "z_t", cfg.target.z)):
        edges = [lo + (hi - lo) * i / bands for i in range(bands + 1)]
        rows = []
        for i, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            inside = (df[col] >= a) & ((df[col] <= b) if i == bands - 1 else (df[col] < b))
            n = int(inside.sum())
            rows.append({"range": [a, b], "num_configs": n,
                         "success_rate": float(df.loc[inside, "success"].mean()) if n else math.nan})
        out[key] = rows
    return out


def band_line(bands: dict[str, list[dict[str, Any]]]) -> str:
    """One line of ``band_success``: success per distance band, then per elevation band."""
    def part(rows: list[dict[str, Any]]) -> str:
        return ", ".join(f"{r['range'][0]:g}-{r['range'][1]:g} m {100 * r['success_rate']:.1f} %" for r in rows)
    return f"by distance: {part(bands['distance_m'])}; by elevation: {part(bands['elevation_m'])}"


def evaluate(checkpoint: str | Path, num_configs: int = 4096, seed: int = 0, out: str | Path | None = None,
             configs: str | Path | None = None, batch: int = 1024, overrides: list[str] | None = None,
             progress: bool = True, matmul_dtype: str | None = None) -> dict[str, Any]:
    """Evaluate ``checkpoint``; write summary.json and episodes.csv under ``out`` if given.
    ``matmul_dtype``: the networks' numerics (None: the checkpoint's, or float32 where faster here)."""
    if batch < 1:
        raise ValueError(f"--batch must be >= 1, got {batch}")
    pol = Policy(checkpoint, overrides, matmul_dtype)
    frames = []
    if configs is not None:
        table = read_configs(Path(configs), pol.cfg.env)
        chunks = [table.iloc[i:i + batch] for i in range(0, len(table), batch)]
    else:
        if num_configs < 1:
            raise ValueError(f"--num-configs must be >= 1, got {num_configs}")
        chunks = [None] * math.ceil(num_configs / batch)
    bar = tqdm(total=len(table) if configs is not None else num_configs, unit="configs", disable=not progress)
    for i, chunk in enumerate(chunks):
        n = len(chunk) if chunk is not None else min(batch, num_configs - i * batch)
        env, actor = pol.make_env(n, seed + i)
        frames.append(run_episodes(env, actor, None if chunk is None else config_init(chunk)))
        bar.update(n)
    bar.close()
    df = pd.concat(frames, ignore_index=True)
    summary = {**summarize(df), "checkpoint": str(pol.path), "seed": seed, "matmul_dtype": pol.used_dtype,
               "sim_timestep_s": pol.cfg.env.sim.timestep, "bands": band_success(df, pol.cfg.env)}
    if out is not None:
        write_evaluation(df, summary, out)
    return summary


def write_evaluation(df: pd.DataFrame, summary: dict[str, Any], out: str | Path) -> None:
    """``out/episodes.csv`` and ``out/summary.json`` of an evaluation."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "episodes.csv", index=False)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))


def check_outputs(out: Path, inputs: list[Path]) -> None:
    """``--out`` checked before anything is simulated: a directory that can be made and written,
    and none of the files an evaluation writes there one of its ``inputs``."""
    check_output_dir(out, "--out")
    for name in ("episodes.csv", "summary.json", "table3.csv", "table3.md"):
        check_output_file(out / name, "--out", protect=inputs)


def main(argv: list[str] | None = None) -> None:
    """Command line; expected failures are one ``error:`` line and exit 2."""
    p = argparse.ArgumentParser(prog="python -m np_throw.evaluate",
                                description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--table3", action="store_true",
                   help="the paper's Table III in simulation (np_throw.planning.table3); env.*, plan.* overrides")
    p.add_argument("--num-configs", type=bounded_int(1, MAX_CONFIGS), default=4096)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="directory for summary.json and episodes.csv")
    p.add_argument("--configs", type=Path, default=None, help="CSV of configurations instead of sampling")
    p.add_argument("--batch", type=bounded_int(1, MAX_ENVS), default=1024, help="configurations simulated at once")
    p.add_argument("--matmul-dtype", choices=["float32", "bfloat16"], default=None,
                   help="the networks' numerics (default: the checkpoint's, or float32 where that is faster here)")
    p.add_argument("overrides", nargs="*", help="env.key=value changes to the checkpoint's config")
    args = p.parse_intermixed_args(argv)  # overrides before, between or after the options
    if args.out is not None:
        try:
            check_outputs(args.out, [args.checkpoint, *([args.configs] if args.configs else [])])
        except ValueError as err:
            fail(err)
    if args.table3:
        _table3(args)
        return
    try:
        s = evaluate(args.checkpoint, args.num_configs, args.seed, args.out, args.configs, args.batch, args.overrides,
                     progress=sys.stderr.isatty(), matmul_dtype=args.matmul_dtype)
    except EXPECTED_ERRORS as err:
        fail(err)
    print(f"success rate {100 * s['success_rate']:.1f} % over {s['num_configs']} configurations "
          f"(mean error {s['mean_error_m']:.3f} m, max EE speed {s['mean_max_ee_speed']:.2f} m/s, "
          f"release at {s['mean_release_time_s']:.2f} s; networks in {s['matmul_dtype']})")
    print(band_line(s["bands"]))
    if "median_settle_time_s" in s:
        print(f"after the release: settle time median {s['median_settle_time_s']:.2f} s, 95th percentile "
              f"{s['p95_settle_time_s']:.2f} s ({100 * s['settled_rate']:.1f} % at rest within the horizon); RMS jerk "
              f"{s['median_rms_jerk_after_release']:.1f} rad/s^3 from 0.3 s after it, "
              f"{s['median_rms_jerk_before_release']:.1f} before it (medians)")
    if args.out:
        print(f"wrote {args.out / 'summary.json'} and {args.out / 'episodes.csv'}")


def _table3(args: argparse.Namespace) -> None:
    """``--table3``: see np_throw.planning.table3."""
    from np_throw.config import check_sections, load_section
    from np_throw.planning.config import PlanConfig
    from np_throw.planning.table3 import table3

    try:
        check_sections(args.overrides, ("env", "plan"), "evaluate --table3")
        plan = load_section(PlanConfig, "plan", None, args.overrides)
        _, md = table3(args.checkpoint, args.out, plan, [o for o in args.overrides if o.startswith("env.")],
                       progress=sys.stderr.isatty())
    except EXPECTED_ERRORS as err:
        fail(err)
    print(md)
    if args.out:
        print(f"wrote {args.out / 'table3.csv'} and {args.out / 'table3.md'}")


if __name__ == "__main__":
    run_main(main)  # Ctrl-C: one line 'interrupted', 130
