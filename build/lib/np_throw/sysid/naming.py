"""Naming rounds shared by the arm and the object diagnosis.

Each round fits every candidate effect not yet in the model on the training data (jointly
with the effects found so far), scores it on the held-out data and by the BIC of the
training fit, and names the best candidate only when it is significant: the held-out gap
shrinks by ``min_improvement``, more than half of the held-out items improve, and the BIC
drops by ``bic_threshold``. The next round runs on the augmented model; rounds stop when
nothing is significant or after ``max_rounds``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from tqdm import tqdm

from np_throw.envs.effects import Effect
from np_throw.sysid.arm import EffectList
from np_throw.sysid.config import SysidConfig
from np_throw.sysid.fitting import Fit, bic


class GapLike(Protocol):
    """A gap: its combined value, one value per held-out item, and a JSON form."""

    combined: float
    per_log: np.ndarray

    def as_dict(self) -> dict[str, float]: ...


@dataclass
class Problem:
    """What the rounds need: candidates, a training fit, held-out and training scores."""

    candidates: dict[str, type[Effect]]
    fit: Callable[[Effect, EffectList], Fit]  # fit a candidate on top of the found effects
    heldout: Callable[[EffectList], Any]  # GapLike of (fixed model +) found effects on held-out data
    train_rss: Callable[[EffectList], float]  # training residual sum of squares


@dataclass
class Round:
    """One round: every candidate's score, the winner (or None), the gap before and after."""

    ranking: list[dict]
    winner: Fit | None
    gap_before: Any
    gap_after: Any


def name_effects(problem: Problem, cfg: SysidConfig, n_joints: int = 3,
                 progress: bool = True) -> tuple[list[Round], EffectList, list[np.ndarray]]:
    """Run the rounds; returns them, the named effects (final parameters) and their intervals."""
    found: EffectList = []
    found_ci: list[np.ndarray] = []
    rounds: list[Round] = []
    bar = tqdm(total=cfg.max_rounds * len(problem.candidates), desc="naming", disable=not progress, leave=False)
    for _ in range(cfg.max_rounds):
        g0 = problem.heldout(found)
        r0 = problem.train_rss(found)
        names_in = {e.name for e, _ in found}
        scored = []
        for name, cls in problem.candidates.items():
            bar.update(1)
            if name in names_in:
                continue
            f = problem.fit(cls(), found)
            g1 = problem.heldout(f.found + [(f.effect, f.params)])
            d_bic = f.bic - bic(r0, f.m, 0)
            improved = float(np.mean(g1.per_log < g0.per_log))
            rel = 1.0 - g1.combined / g0.combined if g0.combined > 0 else 0.0
            significant = rel >= cfg.min_improvement and improved > 0.5 and d_bic <= -cfg.bic_threshold
            scored.append((g1.combined, f, {
                "effect": name, "params": f.effect.to_dict(f.params, n_joints),
                "ci95": f.effect.to_dict(f.ci, n_joints), "heldout_gap": g1.as_dict(),
                "heldout_improvement": rel, "heldout_improved_fraction": improved, "delta_bic": float(d_bic),
                "significant": bool(significant),
            }))
        scored.sort(key=lambda s: s[0])
        winner = next((f for _, f, r in scored if r["significant"]), None)
        if winner is not None:
            found = winner.found + [(winner.effect, winner.params)]
            found_ci = winner.found_ci + [winner.ci]
        rounds.append(Round([r for _, _, r in scored], winner, g0, problem.heldout(found)))
        if winner is None:
            break
    bar.close()
    return rounds, found, found_ci


def named_lines(rep: dict) -> list[str]:
    """Summary lines of a report: where, then each named effect with its intervals (or none)."""
    lines = [f"where: {rep['where']['summary']}"]
    for e in rep["effects"]:
        vals = ", ".join(f"{k}={_fmt(v)} +- {_fmt(e['ci95'][k])}" for k, v in e["params"].items())
        lines.append(f"missing effect: {e['effect']} ({vals})")
    if not rep["effects"]:
        lines.append("no missing effect found: no candidate shrinks the held-out gap significantly")
    return lines


def _fmt(v: float | list[float]) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]" if isinstance(v, list) else f"{v:.4g}"
