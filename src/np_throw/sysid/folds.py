"""The naming decision across folds: does each named effect hold on every part of the data, or
only on the one held-out split that named it?

The rounds (``naming.py``) name effects on one random split by trajectory. Here the logs are
split again into ``sysid.folds`` folds by trajectory; for each fold the models the rounds built
(the first round's effect, then it and the second's, ...: nested as the rounds named them) are
refitted on the other folds (each warm-started from its round's parameters, so the fold's own
logs never enter its fit; refined until an iteration gains less than ``sysid.fold_rel_tol``) and
scored on the fold. Per round: the held-out improvement the round's model has over the round
before's, per fold, and the same for the round's strongest other candidates
(``sysid.fold_contenders``; fitted on the fold's training logs over the fold's fit of the round
before, from their round's fit). So each effect is judged as its round judged it: an effect
refitted jointly with a later one trades parameters with it and alone explains less than it
did when named (the servo gains beside viscous friction on the real logs). An
effect is confirmed when it passes the improvement threshold on most folds and its contenders
do not beat it there (by more than ``sysid.occam_margin``, as in the rounds); otherwise the
report says which choice the data do not settle. An unsettled effect that still shrinks most
folds' gaps by a near miss or more stays in the model, flagged, and the later rounds (fitted on
top of it) are judged in turn; one that does not is rejected and the model stops before it.
Only the named models and the contenders are refitted per fold, not every candidate: the rounds'
screening is the expensive part and is done once. The folds share one Jacobian per model: each
model is linearized once on every log (``linearize``), and a fold's refit iterates on that
Jacobian's rows of its training logs (a chord method: an iteration costs its trial steps only).
With ``sysid.fold_learned`` the learned actuator model is trained per fold too, and the whole
fix (named effects and learned model) is scored on each fold.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from np_throw.envs.effects import EFFECTS
from np_throw.sysid.arm import ArmSim, EffectList
from np_throw.sysid.config import SysidConfig
from np_throw.sysid.dataset import Dataset
from np_throw.sysid.fitting import (
    arm_residuals,
    fd_jacobian,
    gap,
    levenberg_marquardt,
    split_columns,
    stacked_bounds,
)
from np_throw.sysid.learned import learn_actuator
from np_throw.sysid.naming import NEAR_MISS, Round

VERDICT_TEXT = {"confirmed": "confirmed",
                "unsettled": "NOT settled by the data (kept in the model, flagged unsettled)",
                "rejected": "rejected (the model stops before it)"}


def fold_indices(n: int, k: int, seed: int) -> list[list[int]]:
    """``k`` folds of trajectory indices 0..n-1 (shuffled by ``seed``, sizes differing by at most one)."""
    if not 2 <= k <= n:
        raise ValueError(f"sysid.folds = {k}: needs 2 <= folds <= {n} logs")
    order = np.random.default_rng(seed + 104729).permutation(n)
    return [sorted(order[i::k].tolist()) for i in range(k)]


def _stacked(model: EffectList) -> tuple[list, np.ndarray, np.ndarray, np.ndarray]:
    """The effects of ``model``, their parameters stacked (within the bounds) and the bounds."""
    free = [e for e, _ in model]
    lo, hi = stacked_bounds(free)
    x0 = np.clip(np.concatenate([np.asarray(p, dtype=float) for _, p in model]), lo, hi)
    return free, x0, lo, hi


def linearize(ds: Dataset, sim: ArmSim, base: EffectList, model: EffectList,
              cfg: SysidConfig) -> tuple[np.ndarray, np.ndarray]:
    """The residual of ``model`` (its effects free) on every log of ``ds`` and its finite-difference
    Jacobian: the rows of a fold's training logs (``Dataset.residual_rows``) start that fold's refit,
    so that the folds share one Jacobian instead of each taking its own every iteration."""
    free, x0, lo, hi = _stacked(model)
    resid = arm_residuals(ds, sim, base, cfg)
    return fd_jacobian(lambda z: resid(free, z), x0, lo, hi)


def refit(train: Dataset, sim: ArmSim, base: EffectList, found: EffectList, cfg: SysidConfig,
          start: tuple[np.ndarray | None, np.ndarray] | None = None) -> EffectList:
    """``found`` refitted jointly on ``train`` from its own parameters (no scan). ``start``: the
    residual on ``train`` there (None: simulated) and a Jacobian (``linearize``'s rows of these
    logs), with which the refinement is a chord method (no Jacobian of its own)."""
    if not found:
        return []
    free, x0, lo, hi = _stacked(found)
    resid = arm_residuals(train, sim, base, cfg)
    r0, jac0 = start if start is not None else (None, None)
    x, _, _ = levenberg_marquardt(lambda z: resid(free, z), x0, lo, hi, cfg.fold_max_iter,
                                  rel_tol=cfg.fold_rel_tol, r0=r0, jac0=jac0)
    return [(e, p[0]) for e, p in split_columns(free, x)]


def contenders(rnd: Round, winner: str, count: int, cfg: SysidConfig) -> dict[str, np.ndarray]:
    """The round's strongest other candidates (significant or near misses, best first) with the
    parameters the round fitted them to (where their fold fits start)."""
    others = [r for r in sorted(rnd.ranking, key=lambda r: -r["heldout_improvement"]) if r["effect"] != winner
              and r["heldout_improvement"] >= NEAR_MISS * cfg.min_improvement]
    return {r["effect"]: EFFECTS[r["effect"]].from_dict(r["params"], 3) for r in others[:count]}


def _sig(effects: EffectList) -> tuple:
    """A hashable signature of an effect list: names and parameter bytes."""
    return tuple((e.name, np.asarray(p, dtype=float).tobytes()) for e, p in effects)


def fold_check(ds: Dataset, make_sim: Callable[[], ArmSim], base: EffectList, rounds: list[Round],
               found: EffectList, cfg: SysidConfig, memo: dict | None = None) -> dict[str, Any]:
    """The per-fold report of the named effects (see the module docstring): ``report.json["folds"]``.
    The folds are independent: ``sysid.workers`` threads take them, each with its own simulator
    from ``make_sim``. ``memo``: a dict shared by calls on the same ``ds`` (diagnose's check ahead
    of the last round and its redo when that round names an effect), which keeps each
    linearization and refit so that a later call reuses those of the models it shares."""
    memo = {} if memo is None else memo

    def kept(key: tuple, fn: Callable, *args: object) -> Any:  # fn(*args), once per key
        if key not in memo:
            memo[key] = fn(*args)
        return memo[key]

    folds = fold_indices(len(ds), min(cfg.folds, len(ds)), cfg.seed)  # a fold per log when there are fewer
    named = [r.winner.effect.name for r in rounds if r.winner is not None]
    # the model after each naming round, with that round's parameters (the last one is ``found``)
    models = [r.winner.found + [(r.winner.effect, r.winner.params)] for r in rounds if r.winner is not None]
    if models and [e.name for e, _ in models[-1]] != [e.name for e, _ in found]:
        raise ValueError("fold_check: the rounds' named effects are not the effects found")
    models[-1:] = [found] if models else []
    rivals = {name: contenders(r, name, cfg.fold_contenders, cfg) for name, r in zip(named, rounds, strict=False)}
    local = threading.local()

    def fold_sim() -> ArmSim:
        if not hasattr(local, "sim"):
            local.sim = make_sim()
        return local.sim

    def training(idx: list[int]) -> list[int]:  # the fold's training logs: all the others
        return [i for i in range(len(ds)) if i not in idx]

    def fold_data(idx: list[int]) -> tuple[ArmSim, Dataset, Dataset]:
        return fold_sim(), ds.subset(training(idx)), ds.subset(idx)

    def rival_gaps(r: int, idx: list[int], sim: ArmSim, train: Dataset, test: Dataset, held: EffectList,
                   keep: np.ndarray) -> dict[str, float]:
        """The combined held-out gap of round ``r``'s contenders, each refitted on ``train`` (rows ``keep``
        of the logs) over ``held`` (the fold's model of the round before) from its round's fit."""
        out = {}
        for c, prior in rivals[named[r]].items():
            r0, jac = rival_lins[r, c].result()
            start = (r0[keep] if r == 0 else None, jac[keep])  # later rounds: held is the fold's, not the named fit
            model = [(EFFECTS[c](), prior)]
            fitted = kept(("refit", tuple(idx), _sig(base + held), _sig(model)),
                          refit, train, sim, base + held, model, cfg, start)
            out[c] = gap(test, sim, base + held + fitted, cfg)[0].combined
        return out

    def one_fold(idx: list[int]) -> tuple[dict[str, Any], list[float]]:
        """The fold's refit, its gaps after each round and the later rounds' contenders (round 1's,
        which need no refit, are a task of their own so that the threads share the work evenly)."""
        sim, train, test = fold_data(idx)
        keep = ds.residual_rows(training(idx))
        starts = [(r0[keep], jac[keep]) for r0, jac in (job.result() for job in lins)]
        fits = [kept(("refit", tuple(idx), _sig(base), _sig(m)), refit, train, sim, base, m, cfg, st)
                for m, st in zip(models, starts, strict=True)]  # fits[r]: round r's model on the fold
        gaps = [gap(test, sim, base + m, cfg)[0] for m in [[], *fits]]
        row: dict[str, Any] = {"logs": [ds.logs[i].name for i in idx],
                               "gap_before": gaps[0].as_dict(), "gap_after": gaps[-1].as_dict(), "rounds": []}
        for r, name in enumerate(named):
            rel = _relative(gaps[r].combined, gaps[r + 1].combined)
            other = rival_gaps(r, idx, sim, train, test, fits[r - 1], keep) if r else {}
            row["rounds"].append({"effect": name, "improvement": rel,
                                  "contenders": {c: _relative(gaps[r].combined, g) for c, g in other.items()}})
        if cfg.fold_learned:  # the whole fix: the learned model trained on this fold's training logs
            _, g_net, info = learn_actuator(train, test, sim, base + fits[-1] if fits else base, cfg, progress=False)
            row["gap_learned"], row["learned_accepted"] = g_net.as_dict(), info["accepted"]
        return row, [g.combined for g in gaps]

    def first_rivals(idx: list[int]) -> dict[str, float]:
        return rival_gaps(0, idx, *fold_data(idx), [], ds.residual_rows(training(idx)))

    def lin(fixed: EffectList, model: EffectList) -> tuple[np.ndarray, np.ndarray]:
        return kept(("linearize", _sig(base + fixed), _sig(model)), linearize, ds, fold_sim(), base + fixed, model, cfg)

    with ThreadPoolExecutor(max_workers=max(1, min(cfg.workers, len(folds)))) as pool:
        # every model the folds refit linearized on every log first (the folds wait for these; nothing
        # waits before them): the named models, and each contender over the named model of the round before
        lins = [pool.submit(lin, [], m) for m in models]
        rival_lins = {(r, c): pool.submit(lin, models[r - 1] if r else [], [(EFFECTS[c](), prior)])
                      for r, name in enumerate(named) for c, prior in rivals[name].items()}
        rows = [pool.submit(one_fold, idx) for idx in folds]  # the dear tasks first
        firsts = [pool.submit(first_rivals, idx) for idx in folds] if named and rivals[named[0]] else []
        per_fold = []
        for k, job in enumerate(rows):
            row, gaps = job.result()
            if firsts:
                row["rounds"][0]["contenders"] = {c: _relative(gaps[0], g) for c, g in firsts[k].result().items()}
            per_fold.append(row)
    report: dict[str, Any] = {"folds": len(folds), "seed": cfg.seed, "per_fold": per_fold, "rounds": []}
    for r, name in enumerate(named):
        imp = np.array([f["rounds"][r]["improvement"] for f in per_fold])
        passes = int((imp >= cfg.min_improvement).sum())
        # as in the rounds, a contender that fits a fold only within occam_margin better does not beat the
        # named effect (a more flexible candidate that contains it always fits a hair better)
        beaten = {c: int(sum(_gap_ratio(f["rounds"][r]["contenders"][c]) * (1 + cfg.occam_margin)
                             < _gap_ratio(f["rounds"][r]["improvement"]) for f in per_fold)) for c in rivals[name]}
        status = verdict(imp, beaten, cfg)
        note = (f"{name}: passes on {passes} of {len(per_fold)} folds"
                + "".join(f"; {c} does better on {b}" for c, b in beaten.items() if b))
        report["rounds"].append({"effect": name, "improvement_per_fold": imp.round(4).tolist(),
                                 "median": float(np.median(imp)), "min": float(imp.min()), "max": float(imp.max()),
                                 "passes": passes, "contenders_better_on": beaten,
                                 "confirmed": status == "confirmed", "status": status,
                                 "folds_disagree": bool(passes not in (0, len(per_fold)) or any(beaten.values())),
                                 "note": note})
    pos = np.array([_relative(f["gap_before"]["pos_rms_rad"], f["gap_after"]["pos_rms_rad"]) for f in per_fold])
    report["named_model"] = {"effects": named, "pos_gap_reduction_per_fold": pos.round(4).tolist(),
                             "pos_gap_reduction_median": float(np.median(pos)),
                             "pos_gap_reduction_range": [float(pos.min()), float(pos.max())]}
    if cfg.fold_learned:
        full = np.array([_relative(f["gap_before"]["pos_rms_rad"], f["gap_learned"]["pos_rms_rad"]) for f in per_fold])
        report["with_learned"] = {"pos_gap_reduction_per_fold": full.round(4).tolist(),
                                  "pos_gap_reduction_median": float(np.median(full)),
                                  "pos_gap_reduction_range": [float(full.min()), float(full.max())],
                                  "accepted_on": int(sum(f["learned_accepted"] for f in per_fold))}
    report["settled"] = all(r["status"] == "confirmed" for r in report["rounds"])
    return report


def verdict(improvement: np.ndarray, beaten: dict[str, int], cfg: SysidConfig) -> str:
    """What the folds say of one round's effect, from its held-out improvement per fold and the
    folds on which each contender beats it: ``confirmed`` (it passes the threshold on most folds
    and no contender beats it on most), ``unsettled`` (not confirmed, but it still shrinks the gap
    of most folds by a near miss or more: a real improvement whose name or size the data do not
    settle; it stays in the model, flagged) or ``rejected`` (the model stops before it)."""
    k = len(improvement)
    passes = int((improvement >= cfg.min_improvement).sum())
    wins = k - max(beaten.values(), default=0)
    if passes > k / 2 and wins > k / 2:
        return "confirmed"
    return "unsettled" if int((improvement >= NEAR_MISS * cfg.min_improvement).sum()) > k / 2 else "rejected"


def fold_lines(rep: dict[str, Any]) -> list[str]:
    """Summary lines of ``report.json["folds"]``."""
    k = rep["folds"]
    lines = []
    for r in rep["rounds"]:
        lines.append(f"folds ({k}): {r['note']}; held-out improvement median {100 * r['median']:.1f} % "
                     f"(range {100 * r['min']:.1f} to {100 * r['max']:.1f} %): {VERDICT_TEXT[r['status']]}")
    m = rep["named_model"]
    if m["effects"]:
        lines.append(f"folds ({k}): the named effects shrink the held-out position gap by "
                     f"{100 * m['pos_gap_reduction_median']:.0f} % (median; range "
                     f"{100 * m['pos_gap_reduction_range'][0]:.0f} to {100 * m['pos_gap_reduction_range'][1]:.0f} %)")
    if "with_learned" in rep:
        w = rep["with_learned"]
        lo, hi = (100 * v for v in w["pos_gap_reduction_range"])
        lines.append(f"folds ({k}): with the learned actuator model trained per fold, by "
                     f"{100 * w['pos_gap_reduction_median']:.0f} % (median; range {lo:.0f} to {hi:.0f} %; "
                     f"it passes the bar on {w['accepted_on']} of {k})")
    return lines


def _gap_ratio(improvement: float) -> float:
    """The gap left, as a fraction of the gap before, of a held-out improvement."""
    return 1.0 - improvement


def _relative(before: float, after: float) -> float:
    return 1.0 - after / before if before > 0 else 0.0
