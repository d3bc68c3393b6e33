"""Train and evaluate a grid of (overrides, seed) cells: ``python -m np_throw.sweep --grid GRID.yaml --out DIR``.

GRID.yaml::

    config: cpu                       # the base run config (a shipped name or a path)
    seeds: [0, 1, 2]
    overrides: [train.max_wall_time_s=1800]      # for every cell (the budget)
    cells:                            # cell name: its overrides
      baseline: []
      history_3: [env.task.obs_history=3]
      rate_10hz: [env.sim.policy_rate=10]
    eval: {num_configs: 4096, seed: 0, overrides: [env.sim.timestep=0.001]}
    resources: {num_cpus: 2, num_gpus: 0}       # per cell, what a Ray task asks for

Every cell trains with ``python -m np_throw.train`` into ``DIR/runs/<cell>_s<seed>`` (its log in
``train.log``), then its ``best.pt`` is evaluated by ``python -m np_throw.evaluate`` into
``eval/summary.json`` there. A killed sweep picks up where it stopped: a cell with an
evaluation is kept, one with a checkpoint resumes training, the others start. Cells run one
after the other here, or as Ray tasks with ``--ray ADDRESS`` (``--ray local`` starts a local
instance; ``pip install -e ".[sweep]"``; on a cluster ``DIR`` must be on storage every node
sees). Either way the sweep writes ``DIR/results.csv`` (one row per cell and seed: frames,
training time, in-run best, evaluated success), ``DIR/summary.csv`` and ``DIR/summary.md``
(mean and standard deviation of the success per cell) and ``DIR/summary.png`` (those as bars,
and each cell's training curve with its in-run evaluations).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from np_throw.cli import fail, run_main
from np_throw.config import ConfigError, check, from_dict, load_yaml, read_yaml
from np_throw.paths import check_output_dir
from np_throw.run_lock import holder
from np_throw.tables import read_csv


@dataclass
class EvalSpec:
    """How each cell's best policy is evaluated."""

    num_configs: int = 4096
    seed: int = 0
    overrides: list[str] = field(default_factory=lambda: ["env.sim.timestep=0.001"])


@dataclass
class Resources:
    """What one cell asks a Ray cluster for."""

    num_cpus: float = 2.0
    num_gpus: float = 0.0


@dataclass
class Grid:
    """A sweep: the base config, the seeds, the common and per-cell overrides."""

    config: str = "cpu"
    seeds: list[int] = field(default_factory=lambda: [0])
    overrides: list[str] = field(default_factory=list)
    cells: dict[str, list[str]] = field(default_factory=dict)
    eval: EvalSpec = field(default_factory=EvalSpec)
    resources: Resources = field(default_factory=Resources)

    def validate(self) -> Grid:
        """Raise ConfigError naming the first bad field; return self."""
        check(bool(self.cells), "grid.cells", "needs at least one cell (name: [overrides])")
        check(bool(self.seeds), "grid.seeds", "needs at least one seed")
        for name, ov in self.cells.items():
            check(isinstance(name, str), f"grid.cells.{name}",
                  f"a cell's name is a string (it names run directories): write '{name}': [...] in quotes")
            check(name.replace("_", "").replace("-", "").isalnum(), f"grid.cells.{name}",
                  "names are letters, digits, - and _ (they name run directories)")
            check(isinstance(ov, list) and all("=" in o for o in ov), f"grid.cells.{name}",
                  f"expected a list of section.key=value overrides, got {ov!r}")
            check(not any(o.startswith("train.seed=") for o in ov), f"grid.cells.{name}",
                  "seeds come from grid.seeds")
        check(self.eval.num_configs >= 1, "grid.eval.num_configs", f"must be >= 1, got {self.eval.num_configs}")
        check(self.resources.num_cpus > 0 and self.resources.num_gpus >= 0, "grid.resources",
              "num_cpus must be > 0 and num_gpus >= 0")
        return self


def load_grid(path: str | Path) -> Grid:
    """A validated Grid from YAML."""
    data = read_yaml_any(path)
    return from_dict(Grid, data, "grid.").validate()


def read_yaml_any(path: str | Path) -> dict[str, Any]:
    """A grid file's mapping (not a run config: its top-level keys are the grid's)."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such grid file")
    try:
        data = load_yaml(p.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"{p}: not valid YAML ({' '.join(str(err).split())})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping with cells:, seeds:, ...")
    return data


class CellError(RuntimeError):
    """A cell's training or evaluation failed; the message names the cell and its log."""


@dataclass
class Job:
    """One (cell, seed) of a sweep."""

    cell: str
    seed: int
    overrides: list[str]

    @property
    def name(self) -> str:
        """Its run directory's name."""
        return f"{self.cell}_s{self.seed}"


def jobs(grid: Grid) -> list[Job]:
    """Every (cell, seed), cells in the grid's order."""
    return [Job(c, s, [*grid.overrides, *ov, f"train.seed={s}"]) for c, ov in grid.cells.items() for s in grid.seeds]


def run_job(job: Job, grid: Grid, out: str | Path) -> dict[str, Any]:
    """Train (or resume) and evaluate one cell; its results row. Runs the commands as a user
    would, so a Ray worker needs nothing but this package."""
    run_dir = Path(out) / "runs" / job.name
    summary_path = run_dir / "eval" / "summary.json"
    status = "kept"
    if not summary_path.is_file():
        busy = holder(run_dir)  # a second sweep of the same DIR: leave the cell to the one training it
        if busy is not None:
            raise CellError(f"cell {job.name}: {run_dir} is being trained by {busy} (another sweep of {out}?); "
                            "wait for it to end")
        if (run_dir / "latest.pt").is_file():
            cmd, status = ["--run-dir", str(run_dir), "--resume"], "resumed"
        else:
            cmd, status = ["--config", grid.config, "--run-dir", str(run_dir), *job.overrides], "trained"
            if run_dir.exists():  # started but killed before its first checkpoint: start over
                for f in ("config.yaml", "progress.csv"):
                    (run_dir / f).unlink(missing_ok=True)
        run_dir.mkdir(parents=True, exist_ok=True)
        _run([sys.executable, "-m", "np_throw.train", *cmd], run_dir / "train.log", job)
        e = grid.eval
        _run([sys.executable, "-m", "np_throw.evaluate", "--checkpoint", str(run_dir / "best.pt"), "--num-configs",
              str(e.num_configs), "--seed", str(e.seed), "--out", str(run_dir / "eval"), *e.overrides],
             run_dir / "eval.log", job)
    summary = json.loads(summary_path.read_text())
    progress = read_csv(run_dir / "progress.csv", "progress")
    last = progress.iloc[-1]
    evals = progress["eval_success"].dropna() if "eval_success" in progress else pd.Series(dtype=float)
    in_run = evals.max() if len(evals) else progress["success_rate"].max()  # the deterministic evaluations, if any
    return {"cell": job.cell, "seed": job.seed, "overrides": " ".join(grid.cells[job.cell]), "status": status,
            "frames": int(last["frames"]), "wall_time_s": round(float(last["wall_time_s"]), 1),
            "best_in_run": round(float(in_run), 4), "success_rate": summary["success_rate"],
            "eval_configs": summary["num_configs"], "run_dir": str(run_dir)}


def _run(cmd: list[str], log: Path, job: Job) -> None:
    with log.open("a") as fh:
        res = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT)
    if res.returncode != 0:
        raise CellError(f"cell {job.name}: {' '.join(cmd[2:4])} failed (exit {res.returncode}); see {log}")


def run_local(grid: Grid, out: Path, progress: bool = True) -> list[dict[str, Any]]:
    """The cells one after the other."""
    rows = []
    for job in tqdm(jobs(grid), desc="sweep", unit="cell", disable=not progress):
        rows.append(run_job(job, grid, out))
    return rows


def run_ray(grid: Grid, out: Path, address: str) -> list[dict[str, Any]]:
    """The cells as Ray tasks (``address``: a cluster's, or ``local`` for a local instance)."""
    try:
        import ray
    except ImportError as err:
        raise ImportError("--ray needs ray: pip install -e \".[sweep]\"") from err
    started = not ray.is_initialized()
    if started:
        ray.init(address=None if address == "local" else address, include_dashboard=False,
                 log_to_driver=False, ignore_reinit_error=True)
    try:
        task = ray.remote(num_cpus=grid.resources.num_cpus, num_gpus=grid.resources.num_gpus)(run_job)
        return ray.get([task.remote(job, grid, str(out.resolve())) for job in jobs(grid)])
    finally:
        if started:
            ray.shutdown()


def write_results(rows: list[dict[str, Any]], out: Path) -> pd.DataFrame:
    """results.csv, and summary.csv / summary.md (per cell: seeds, mean and std of the success)."""
    df = pd.DataFrame(rows)
    df.to_csv(out / "results.csv", index=False)
    g = df.groupby("cell", sort=False)
    summary = pd.DataFrame({
        "overrides": g["overrides"].first(), "seeds": g["seed"].count(),
        "success_mean": (100 * g["success_rate"].mean()).round(2),
        "success_std": (100 * g["success_rate"].std(ddof=0)).round(2),
        "frames_mean": g["frames"].mean().round(0).astype(int), "wall_time_s_mean": g["wall_time_s"].mean().round(0),
    }).reset_index()
    summary.to_csv(out / "summary.csv", index=False)
    from np_throw.study.cells import markdown_table

    (out / "summary.md").write_text("# Sweep summary\n\nEvaluated success (%) per cell over its seeds.\n\n"
                                    + markdown_table(summary) + "\n")
    plot_summary(summary, df, out / "summary.png")
    return summary


def plot_summary(summary: pd.DataFrame, rows: pd.DataFrame, path: Path) -> Path:
    """``summary.png``: each cell's evaluated success (mean and std over seeds; the first cell,
    the reference, starred as in the paper's Fig. 5) and, against frames, each cell and seed's
    training success with its in-run deterministic evaluations as dots."""
    from np_throw.plot import load_progress, plt  # np_throw.plot selects the Agg backend first

    fig, (bars, curves) = plt.subplots(1, 2, figsize=(12, 0.9 + 0.45 * len(summary) + 2.5))
    y = list(range(len(summary)))[::-1]
    bars.barh(y, summary["success_mean"], xerr=summary["success_std"], color="tab:blue", alpha=0.8, capsize=3)
    bars.plot(summary["success_mean"].iloc[0] + 3, y[0], "*", color="gold", ms=14, mec="k")
    for yi, m in zip(y, summary["success_mean"], strict=True):
        bars.text(m + 7, yi, f"{m:.1f} %", va="center", fontsize=8)
    bars.set_yticks(y, summary["cell"])
    bars.set_xlim(0, 110)
    bars.set_xlabel("evaluated success (%)")
    for row in rows.itertuples():
        if not (Path(row.run_dir) / "progress.csv").is_file():
            continue
        d = load_progress(row.run_dir)
        (line,) = curves.plot(d["frames"], 100 * d["success_rate"], lw=1, label=f"{row.cell} (seed {row.seed})")
        if "eval_success" in d and d["eval_success"].notna().any():
            e = d.dropna(subset=["eval_success"])
            curves.plot(e["frames"], 100 * e["eval_success"], "o", ms=5, color=line.get_color())
    curves.set_xlabel("env frames")
    curves.set_ylabel("training success (%); dots: in-run deterministic evaluations")
    if curves.lines:
        curves.legend(fontsize=7)
    for ax in (bars, curves):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> pd.DataFrame:
    """Command line; expected failures (a bad grid, a failing cell) are one ``error:`` line and exit 2."""
    p = argparse.ArgumentParser(prog="python -m np_throw.sweep",
                                description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--grid", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the cells as Ray tasks (local: start a local instance)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    grid = load_grid(args.grid)
    read_yaml(grid.config)  # a missing base config fails now, not in the first cell
    check_output_dir(args.out, "--out")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "grid.json").write_text(json.dumps(asdict(grid), indent=2))
    try:
        rows = run_ray(grid, args.out, args.ray) if args.ray else run_local(grid, args.out, not args.no_progress)
    except CellError as err:
        fail(err)
    summary = write_results(rows, args.out)
    print((args.out / "summary.md").read_text())
    return summary


if __name__ == "__main__":
    run_main(main)
