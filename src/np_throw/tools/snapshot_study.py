"""How a run's policy changed: evaluate its snapshots by target distance.

Evaluates every ``<run_dir>/snapshots/iter_NNNN.pt`` (``train.snapshot_every``) with the
deterministic policy on one fixed set of configurations (default: the run's own
``eval_configs.csv``, so each iteration is judged on the same throws) and reports, per
iteration and target-distance band, the success rate and the median release time. The
switch from the flick (release at ~0.5 s whatever the distance) to the wind-up throw
(later release the farther the target) shows as release times that spread apart by band::

    python -m np_throw.tools.snapshot_study runs/NAME env.sim.timestep=0.001

writes ``runs/NAME/snapshot_study.csv`` and ``runs/NAME/snapshot_study.png``.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from tqdm import tqdm  # noqa: E402

from np_throw.cli import fail, run_main
from np_throw.evaluate import evaluate  # noqa: E402

BANDS_M = (1.5, 2.0, 2.5, 3.0, 3.5)  # target distance bands (Table I: 1.5-3.5 m)


def by_distance(episodes: pd.DataFrame) -> pd.DataFrame:
    """Success rate and median release time (released throws) per target-distance band."""
    band = pd.cut(episodes["r_t"], list(BANDS_M), include_lowest=True)
    released = episodes["release_time"].where(episodes["released"].astype(bool))
    return pd.DataFrame({"success": episodes["success"].astype(float).groupby(band, observed=False).mean(),
                         "release_time_s": released.groupby(band, observed=False).median()})


def study(run_dir: Path, configs: Path, overrides: list[str]) -> pd.DataFrame:
    """One row per snapshot and band."""
    snaps = sorted((run_dir / "snapshots").glob("iter_*.pt"))
    if not snaps:
        fail(f"no snapshots in {run_dir / 'snapshots'} (train.snapshot_every)")
    if not configs.is_file():
        fail(f"no configurations {configs} (train.eval_every writes the run's; or pass --configs)")
    rows = []
    for path in tqdm(snaps, unit="snapshots"):
        out = run_dir / "snapshot_evals" / path.stem
        evaluate(path, configs=configs, out=out, overrides=overrides, progress=False)
        bands = by_distance(pd.read_csv(out / "episodes.csv"))
        it = int(re.findall(r"\d+", path.stem)[0])
        for band, row in bands.iterrows():
            rows.append({"iteration": it, "band": f"{band.left:.1f}-{band.right:.1f} m", **row.to_dict()})
    return pd.DataFrame(rows)


def plot(table: pd.DataFrame, out: Path) -> None:
    """Success and median release time per band against the iteration."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for band, g in table.groupby("band", sort=True):
        axes[0].plot(g["iteration"], g["success"], marker="o", label=band)
        axes[1].plot(g["iteration"], g["release_time_s"], marker="o", label=band)
    axes[0].set(xlabel="iteration", ylabel="success (deterministic)", ylim=(0, 1), title="success by target distance")
    axes[1].set(xlabel="iteration", ylabel="median release time (s)", title="release time by target distance")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(title="r_t")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    """Command line."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path)
    p.add_argument("overrides", nargs="*", help="env overrides for the evaluation (env.sim.timestep=0.001)")
    p.add_argument("--configs", type=Path, default=None,
                   help="CSV of configurations (default: the run's eval_configs.csv)")
    args = p.parse_args(argv)
    table = study(args.run_dir, args.configs or args.run_dir / "eval_configs.csv", args.overrides)
    table.to_csv(args.run_dir / "snapshot_study.csv", index=False)
    plot(table, args.run_dir / "snapshot_study.png")
    print(table.pivot(index="iteration", columns="band", values=["success", "release_time_s"]).round(2).to_string())


if __name__ == "__main__":
    run_main(main)
