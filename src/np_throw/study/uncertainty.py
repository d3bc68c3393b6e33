"""Fig. 7: uncertainty-aware training against friction error. Policies trained with the static and
dynamic friction they observe off by U(-nu, nu) (``env.object.estimate_noise``) are each evaluated
with the test error growing (``NOISE_LEVELS``, on mu_s and mu_k together) and with the dynamic
friction's estimate drawn on its own from its Table I range (the right panel: success over the
estimate's error).

The paper finds the policy trained on exact models ("None", here "exact") dropping fastest as the test error
grows, the uncertainty-aware ones degrading more gracefully, and training with fully random
friction ("Full") learning only the near targets. ``report`` reads ours the same way: each
policy's success at no error, at the largest, and the drop between them.
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from np_throw.envs.config import EnvConfig  # noqa: E402
from np_throw.study.cells import Cell, binned, markdown_table  # noqa: E402

NOISE_LEVELS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)  # test error +-nu on mu_s and mu_k
FRICTION = ("mu_s", "mu_k")
ERROR_BINS = np.linspace(-0.8, 0.8, 9)  # estimate - truth of mu_k (Table I's range is 0.8 wide)


def noise_cell(nu: float) -> Cell:
    """The cell whose friction estimates are off by U(-nu, nu)."""
    return Cell(f"nu_{nu:g}", [f"env.object.estimate_noise.{f}={nu}" for f in FRICTION], group="test error")


def cells() -> list[Cell]:
    """One cell per test error level and the dynamic-friction sensitivity cell."""
    return [*(noise_cell(nu) for nu in NOISE_LEVELS), Cell("mu_k_estimate", observe="mu_k", group="sensitivity")]


def label(cfg: EnvConfig) -> str:
    """A policy's name by the friction noise it trained with: exact (the paper's "None"; not
    spelled None, which pandas reads back from a CSV as missing) or +-nu."""
    nu = max(float(cfg.object.estimate_noise.get(f, 0.0)) for f in FRICTION)
    return "exact" if nu == 0 else f"+-{nu:g}"


def tables(df: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(success per policy and test error level, success per policy over mu_k's estimate error)."""
    levels = []
    for (policy, cell), d in df[df["cell"] != "mu_k_estimate"].groupby(["policy", "cell"], sort=False):
        levels.append({"policy": policy, "test_noise": float(cell.removeprefix("nu_")), "episodes": len(d),
                       "success_rate": round(100 * float(d["success"].mean()), 2)})
    sens = []
    for policy, d in df[df["cell"] == "mu_k_estimate"].groupby("policy", sort=False):
        rows = binned(d.assign(err=d["mu_k_obs"] - d["mu_k"]), "err", ERROR_BINS)
        rows.insert(0, "policy", policy)
        sens.append(rows.rename(columns={"x_lo": "error_lo", "x_hi": "error_hi"}))
    return pd.DataFrame(levels), pd.concat(sens, ignore_index=True) if sens else pd.DataFrame()


def figure(levels: pd.DataFrame, sens: pd.DataFrame) -> Figure:
    """Left: success over the test error per policy; right: over mu_k's estimate error."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for policy, d in levels.groupby("policy", sort=False):
        a.plot(d["test_noise"], d["success_rate"], "o-", label=f"trained {policy}")
    a.set(xlabel="test friction error +-nu (mu_s, mu_k)", ylabel="success (%)", ylim=(0, 101),
          title="success under friction error")
    a.legend()
    for policy, d in sens.groupby("policy", sort=False):
        b.plot(0.5 * (d["error_lo"] + d["error_hi"]), d["success_rate"], "o-", label=f"trained {policy}")
    b.axvline(0, color="k", lw=0.6)
    b.set(xlabel="estimated - true mu_k", ylabel="success (%)", ylim=(0, 101), title="sensitivity to mu_k")
    b.legend()
    fig.tight_layout()
    return fig


def report(levels: pd.DataFrame) -> tuple[str, list[dict[str, Any]]]:
    """The per-policy reading beside the paper's finding, and the same as summary rows."""
    lo, hi = min(NOISE_LEVELS), max(NOISE_LEVELS)
    pivot = levels.pivot(index="policy", columns="test_noise", values="success_rate")
    pivot = pivot.reindex(levels["policy"].drop_duplicates())
    drops = [{"policy": p, "at_0": float(r[lo]), "at_max": float(r[hi]), "drop": round(float(r[lo] - r[hi]), 2)}
             for p, r in pivot.iterrows()]
    table = pivot.reset_index()
    table.columns = ["policy", *(f"+-{c:g}" for c in pivot.columns)]
    text = ("# Uncertainty-aware training (Fig. 7)\n\n"
            f"Success (%) of each policy (by the friction noise it trained with) as the friction estimates it "
            f"is told are off by U(-nu, nu) on mu_s and mu_k:\n\n{markdown_table(table)}\n\n"
            + "\n".join(f"- trained {d['policy']}: {d['at_0']:.1f} % at no error, {d['at_max']:.1f} % at +-{hi:g} "
                        f"(drop {d['drop']:.1f} points)" for d in drops)
            + "\n\nThe paper: the policy trained on exact models drops fastest, the uncertainty-aware ones degrade "
            "more gracefully, and fully random friction learns only the near targets.\n")
    return text, drops


def outputs(df: pd.DataFrame, cfg: EnvConfig, seeds: list[int]) -> tuple[pd.DataFrame, Figure, str, dict[str, Any]]:
    """(csv rows, figure, markdown, summary) of the study's episodes (``df`` has a ``policy`` column)."""
    levels, sens = tables(df)
    text, drops = report(levels)
    rows = pd.concat([levels.assign(kind="test_noise"), sens.assign(kind="mu_k_estimate")], ignore_index=True)
    return rows, figure(levels, sens), text, {"policies": drops}
