"""Learning curves: ``python -m np_throw.plot RUN_DIR [RUN_DIR ...] [--out DIR]``.

Reads each run's ``progress.csv`` and writes ``learning_curves.png``: success rate and mean
return against frames and against wall time (one line per run; the deterministic evaluations
of ``train.eval_every``, where the run has them, as dashed lines with markers). ``--reference``
adds the paper's result and the CPU goal (docs/results.md) as reference lines.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from np_throw.cli import run_main  # noqa: E402
from np_throw.paths import check_output_file  # noqa: E402
from np_throw.tables import read_table  # noqa: E402

# The paper's headline (Sec. V: ~99 % after 1000 epochs, 2.62e8 frames, a little over an hour on
# an RTX 4090 laptop GPU) and the 2-core goal of the training issue (95 % within 2 hours).
DRAWN_COLUMNS = ["frames", "wall_time_s", "success_rate", "mean_return"]  # what the figure draws
FIGURE = "learning_curves.png"
PAPER = {"success": 99.0, "frames": 2.62e8, "wall_min": 60.0}
CPU_GOAL = {"success": 95.0, "wall_min": 120.0}


def load_progress(run_dir: Path) -> pd.DataFrame:
    """A run's progress.csv; a clear error if there is none, it is empty, has no rows or lacks a
    column the figure draws (``DRAWN_COLUMNS``, finite numbers)."""
    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no progress.csv in {run_dir}")
    return read_table(path, DRAWN_COLUMNS, "progress")


def draw_runs(run_dirs: list[Path], reference: bool = False) -> Figure:
    """The 2 x 2 figure for ``run_dirs``; with ``reference``, the paper's result and the CPU goal."""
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
    if reference:
        axes[0, 0].axhline(PAPER["success"], color="k", ls=":", lw=1,
                           label=f"paper: {PAPER['success']:.0f} % after {PAPER['frames']:.2e} frames (GPU)")
        axes[0, 1].axhline(PAPER["success"], color="k", ls=":", lw=1)
        marks = [axes[0, 1].plot([PAPER["wall_min"]], [PAPER["success"]], "k*", ms=9,
                                 label=f"paper: {PAPER['success']:.0f} % in ~{PAPER['wall_min']:.0f} min "
                                       "(RTX 4090)")[0],
                 axes[0, 1].plot([CPU_GOAL["wall_min"]], [CPU_GOAL["success"]], "rX", ms=8,
                                 label=f"goal here: {CPU_GOAL['success']:.0f} % in {CPU_GOAL['wall_min']:.0f} min "
                                       "(2 CPU cores)")[0]]
        axes[0, 1].legend(handles=marks, loc="lower right", fontsize=8)  # the runs are named on the left
    axes[0, 0].set_ylabel("success rate (%)")
    axes[1, 0].set_ylabel("mean episode return")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("np_throw training")
    fig.tight_layout()
    return fig


def plot_runs(run_dirs: list[Path], out: Path, reference: bool = False) -> Path:
    """Write ``draw_runs``' figure to ``out/learning_curves.png`` (checked first, as every run's
    progress.csv is, before anything is drawn)."""
    path = check_output_file(Path(out) / FIGURE, "--out")
    for run in run_dirs:
        load_progress(run)
    fig = draw_runs(run_dirs, reference)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    """Command line; expected failures are one ``error:`` line and exit 2."""
    p = argparse.ArgumentParser(prog="python -m np_throw.plot",
                                description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--out", type=Path, default=None, help="default: the first run dir")
    p.add_argument("--reference", action="store_true",
                   help="draw the paper's ~99 %% (2.62e8 frames, ~1 h on a GPU) and the 95 %%-in-2-h CPU goal")
    args = p.parse_args(argv)
    print(f"wrote {plot_runs(args.runs, args.out or args.runs[0], args.reference)}")


if __name__ == "__main__":
    run_main(main)
