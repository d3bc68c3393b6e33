"""Learning curves: ``python -m np_throw.plot RUN_DIR [RUN_DIR ...] [--out DIR]``.

Reads each run's ``progress.csv`` and writes ``learning_curves.png``: success rate and mean
return against frames and against wall time (one line per run; the deterministic evaluations
of ``train.eval_every``, where the run has them, as dashed lines with markers).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402


def load_progress(run_dir: Path) -> pd.DataFrame:
    """A run's progress.csv; a clear error if there is none."""
    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no progress.csv in {run_dir}")
    return pd.read_csv(path)


def plot_runs(run_dirs: list[Path], out: Path) -> Path:
    """Write the 2 x 2 figure for ``run_dirs`` to ``out/learning_curves.png``."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey="row")
    for run in run_dirs:
        df = load_progress(run)
        label = Path(run).name
        for col, (x, xlabel) in enumerate([("frames", "env frames"), ("wall_time_s", "wall time (min)")]):
            xs = df[x] / (60.0 if x == "wall_time_s" else 1.0)
            (line,) = axes[0, col].plot(xs, 100 * df["success_rate"], label=label)
            evals = df["eval_success"].notna() if "eval_success" in df else None
            if evals is not None and evals.any():
                axes[0, col].plot(xs[evals], 100 * df.loc[evals, "eval_success"], "o--", ms=3,
                                  color=line.get_color(), label=f"{label}: deterministic eval")
            axes[1, col].plot(xs, df["mean_return"], label=label)
            axes[1, col].set_xlabel(xlabel)
    axes[0, 0].set_ylabel("success rate (%)")
    axes[1, 0].set_ylabel("mean episode return")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    axes[0, 0].legend()
    fig.suptitle("np_throw training")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "learning_curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    """Command line."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--out", type=Path, default=None, help="default: the first run dir")
    args = p.parse_args(argv)
    try:
        path = plot_runs(args.runs, args.out or args.runs[0])
    except FileNotFoundError as err:
        raise SystemExit(f"error: {err}") from err
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
