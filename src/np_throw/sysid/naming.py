"""Naming rounds shared by the arm and the object diagnosis.

Each round fits every candidate effect not yet named on the training data (first with the
effects found so far held, jointly with them when that screen comes near enough), scores it
on the held-out data and by the BIC of the training fit, and names the best candidate only
when it is significant: the held-out gap shrinks by ``min_improvement``, more than half of the
held-out items it changes at all improve, and the BIC drops by ``bic_threshold``; of
significant candidates within ``occam_margin`` of the best held-out gap, the one with the
lowest BIC. The next round runs on the augmented model; rounds stop when nothing is
significant or after ``max_rounds``.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from tqdm import tqdm

from np_throw.envs.effects import Effect
from np_throw.sysid.arm import EffectList
from np_throw.sysid.config import SysidConfig
from np_throw.sysid.fitting import Fit, bic

UNCHANGED = 1e-6  # a held-out item whose gap moves by less than this fraction is one the candidate leaves alone
NEAR_MISS = 0.5  # a candidate that reaches this fraction of the improvement threshold is reported as near


class GapLike(Protocol):
    """A gap: its combined value, one value per held-out item, and a JSON form."""

    combined: float
    per_log: np.ndarray

    def as_dict(self) -> dict[str, float]: ...


@dataclass
class Problem:
    """What the rounds need: candidates, a training fit, held-out and training scores."""

    candidates: dict[str, type[Effect]]
    fit: Callable[..., Fit]  # fit(candidate, found, joint=True, screen=None, prior=None): on top of the found effects
    heldout: Callable[[EffectList], Any]  # GapLike of (fixed model +) found effects on held-out data
    train_rss: Callable[[EffectList], float]  # training residual sum of squares
    refit: Callable[[Fit], dict | None] | None = None  # refit with the unidentified parameters frozen
    workers: int = 1  # candidates of a round fitted side by side in this many threads (the callables
    # must then be safe to call from several threads at once)
    cost: Callable[[Effect], float] | None = None  # a rough cost of a candidate's first-round fit; with
    # workers, the first round starts the dearest first


@dataclass
class Round:
    """One round: every candidate's score, the winner (or None), the gap before and after."""

    ranking: list[dict]
    winner: Fit | None
    gap_before: Any
    gap_after: Any


def name_effects(problem: Problem, cfg: SysidConfig, n_joints: int = 3, progress: bool = True,
                 before_last: Callable[[EffectList, list[Round]], None] | None = None,
                 ) -> tuple[list[Round], EffectList, list[np.ndarray]]:
    """Run the rounds; returns them, the named effects (final parameters) and their intervals.
    ``before_last(found, rounds)`` is called as the last round the config allows starts, with the
    effects named so far (the list returned if that round names nothing) and the rounds done: what
    follows the rounds can start beside it."""
    found: EffectList = []
    found_ci: list[np.ndarray] = []
    rounds: list[Round] = []
    prior: dict[str, np.ndarray] = {}  # each candidate's parameters as the round before fitted them
    gain_before: dict[str, float] = {}  # and its held-out improvement then
    bar = tqdm(total=cfg.max_rounds * len(problem.candidates), desc="naming", disable=not progress, leave=False)

    def score(name: str, cls: type[Effect], g0: Any, r0: float) -> tuple[float, Fit, dict]:
        # with effects found, a candidate is first fitted with them held; only one whose screen
        # reaches screen x the threshold is refitted jointly with them (from the same scan point)
        f = problem.fit(cls(), found, joint=not found, prior=prior.get(name))
        g1 = problem.heldout(f.found + [(f.effect, f.params)])
        screened = _relative(g0, g1) if found else None
        if found and screened >= cfg.screen * cfg.min_improvement:
            f = problem.fit(cls(), found, screen=f)
            g1 = problem.heldout(f.found + [(f.effect, f.params)])
        d_bic = f.bic - bic(r0, f.m, 0)
        # of the held-out items the candidate changes at all (an effect that acts only in fast
        # motion, e.g. a torque limit, leaves slower logs exactly as they were), the share it improves
        changed = np.abs(g1.per_log - g0.per_log) > UNCHANGED * np.abs(g0.per_log)
        improved = float(np.mean(g1.per_log[changed] < g0.per_log[changed])) if changed.any() else 0.0
        rel = _relative(g0, g1)
        significant = rel >= cfg.min_improvement and improved > 0.5 and d_bic <= -cfg.bic_threshold
        bar.update(1)
        return g1.combined, f, {
            "effect": name, "params": f.effect.to_dict(f.params, n_joints),
            "ci95": f.effect.to_dict(f.ci, n_joints), "heldout_gap": g1.as_dict(),
            "heldout_improvement": rel, "threshold": cfg.min_improvement,
            "heldout_improved_fraction": improved, "delta_bic": float(d_bic),
            "significant": bool(significant), "refitted_jointly": f.joint,
            "screen_improvement": screened,
            "near_miss": bool(not significant and rel >= NEAR_MISS * cfg.min_improvement),
            "quality": f.quality,
        }

    pool = ThreadPoolExecutor(problem.workers) if problem.workers > 1 else None
    try:
        for k in range(cfg.max_rounds):
            if before_last is not None and k == cfg.max_rounds - 1:
                before_last(found, list(rounds))
            g0 = problem.heldout(found)
            r0 = problem.train_rss(found)
            names_in = {e.name for e, _ in found}
            todo = [(name, cls) for name, cls in problem.candidates.items() if name not in names_in]
            bar.update(len(problem.candidates) - len(todo))
            if pool is None:
                scored = [score(name, cls, g0, r0) for name, cls in todo]
            else:
                # the dearest first, so that no thread is left alone at the end: in later rounds those
                # that explained most in the round before (likeliest to pass the screen and be
                # refitted jointly), in the first by their estimated cost
                order = list(range(len(todo)))
                if gain_before:
                    order.sort(key=lambda i: -gain_before.get(todo[i][0], 0.0))
                elif problem.cost is not None:
                    order.sort(key=lambda i: -problem.cost(todo[i][1]()))
                jobs = {i: pool.submit(score, *todo[i], g0, r0) for i in order}
                scored = [jobs[i].result() for i in range(len(todo))]  # in the candidates' order
            scored.sort(key=lambda s: s[0])
            prior = {f.effect.name: f.params for _, f, _ in scored}
            gain_before = {r["effect"]: r["heldout_improvement"] for _, _, r in scored}
            sig = [(g, f) for g, f, r in scored if r["significant"]]
            # a flexible candidate that contains a simpler one fits the held-out logs a hair better:
            # among those within occam_margin of the best, the lowest BIC is named
            near = [f for g, f in sig if g <= sig[0][0] * (1 + cfg.occam_margin)] if sig else []
            winner = min(near, key=lambda f: f.bic) if near else None
            if problem.refit is not None:  # the best candidate, and the one named, with what is unidentified frozen
                for _, f, r in scored:
                    if f is scored[0][1] or f is winner:
                        r["refit_frozen"] = problem.refit(f)
            if winner is not None:
                found = winner.found + [(winner.effect, winner.params)]
                found_ci = winner.found_ci + [winner.ci]
            rounds.append(Round([r for _, _, r in scored], winner, g0, problem.heldout(found)))
            if winner is None:
                break
    finally:
        if pool is not None:
            pool.shutdown()
    bar.close()
    return rounds, found, found_ci


def named_lines(rep: dict) -> list[str]:
    """Summary lines of a report: where, then each named effect with its intervals (or none)."""
    lines = [f"where: {rep['where']['summary']}"]
    for e in rep["effects"]:
        vals = ", ".join(f"{k}={_fmt(v)} +- {_fmt(e['ci95'][k])}" for k, v in e["params"].items())
        flag = "; NOT settled by the folds (see below)" if e.get("folds") == "unsettled" else ""
        lines.append(f"missing effect: {e['effect']} ({vals}){flag}")
    if not rep["effects"]:
        lines.append("no missing effect found: no candidate shrinks the held-out gap significantly")
    ranking = rep["rounds"][0]["ranking"] if rep.get("rounds") else rep.get("ranking", [])
    if ranking:
        lines.append("candidates (first round; held-out improvement against the threshold):")
    for r in ranking:
        flag = "named" if r["significant"] else ("near miss" if r.get("near_miss") else "")
        lines.append(f"  {r['effect']:<22} {100 * r['heldout_improvement']:6.1f} % / "
                     f"{100 * r.get('threshold', float('nan')):.0f} %  {flag}".rstrip())
        q = r.get("quality") or {}
        for b in q.get("at_bound", []):
            lines.append(f"    {b['param']} = {b['value']:.4g} at its {b['bound']} bound")
        for u in q.get("unidentified", []):
            lines.append(f"    {u['param']} = {u['value']:.4g} +- {u['ci95']:.3g}: not identified ({u['why']})")
        for c in q.get("correlated", []):
            lines.append(f"    {c['params'][0]} and {c['params'][1]} traded off (r = {c['r']:+.2f})")
        rf = r.get("refit_frozen")
        if rf and rf.get("rss_ratio") is not None:
            lines.append(f"    refit with {', '.join(rf['frozen'])} frozen: training RSS x {rf['rss_ratio']:.3f}")
    return lines


def _relative(g0: GapLike, g1: GapLike) -> float:
    """How much of the held-out gap ``g0`` the gap ``g1`` removes (a fraction)."""
    return 1.0 - g1.combined / g0.combined if g0.combined > 0 else 0.0


def _fmt(v: float | list[float]) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]" if isinstance(v, list) else f"{v:.4g}"
