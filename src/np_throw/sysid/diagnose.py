"""Find, name and fix the effect the arm model is missing (``python -m np_throw.sysid diagnose``).

1. Where: residuals per joint, time window and operating condition (``where.py``).
2. Candidates: every effect of the library not yet named in this run (``effects.py``).
3. Naming (``naming.py``): each candidate is fitted on the training trajectories and
   scored on held-out ones (split by trajectory) and by the BIC of the training fit; the
   best is named only when significant, else no missing effect is reported. Effects stack:
   the next round runs on the augmented model; a candidate is screened with the earlier
   effects held and refitted jointly with them when the screen comes near enough.
   Every candidate's report says its improvement against the threshold (near misses
   flagged), its parameters at a bound, unidentified or traded off against each other
   (``fitting.fit_quality``), and the best one is refitted with the unidentified frozen.
4. What is left: a sparse regression of the acceleration the named effects still miss on a
   library of named features (``sparse.py``), its terms as an equation, scored on the
   held-out logs; when it finds structure there, a learned actuator model (``learned.py``,
   the fix of last resort, named as a network, not an effect) kept if it shrinks the
   held-out gap by ``min_improvement``.
5. Fix and show: the augmented model as an env config (``model.yaml``), ``report.json``,
   plots before / after.

Speed: a round's candidates are fitted in ``sysid.workers`` threads, each with its own
simulator, and step 4 starts beside the last round the config allows (on the model as it
stands; redone if that round names an effect). Neither changes a result.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from np_throw.envs.actuator_net import LearnedActuator
from np_throw.envs.config import PLANAR_JOINTS
from np_throw.envs.effects import EFFECTS, effects_to_config, parse_effects
from np_throw.planning.config import PlanConfig
from np_throw.sysid.arm import ArmSim, EffectList
from np_throw.sysid.config import SysidRun
from np_throw.sysid.dataset import Dataset
from np_throw.sysid.fitting import Gap, arm_residuals, fit_cost, fit_effect, gap, refit_frozen
from np_throw.sysid.folds import fold_check, fold_lines
from np_throw.sysid.learned import learn_actuator
from np_throw.sysid.logs import RobotLog
from np_throw.sysid.naming import Problem, Round, name_effects, named_lines
from np_throw.sysid.sparse import propose
from np_throw.sysid.where import where


@dataclass
class Diagnosis:
    """Everything ``diagnose`` found."""

    rounds: list[Round]
    base: EffectList
    found: EffectList  # named effects with their final (jointly refitted) parameters
    found_ci: list[np.ndarray]
    train: list[str]
    test: list[str]
    where_before: dict
    where_after: dict
    gap_before: Gap
    gap_after: Gap
    sims: dict = field(default_factory=dict)  # before / after simulated q, qd on all logs
    sparse: dict = field(default_factory=dict)  # sparse.propose on what the named effects still miss
    learned: LearnedActuator | None = None  # the learned actuator model, when it was kept
    learned_info: dict = field(default_factory=dict)  # learned.learn_actuator's report entry
    folds: dict | None = None  # folds.fold_check's report (None: sysid.folds is 0)
    phases: dict = field(default_factory=dict)  # name -> [start, end] s from the call: where the time went


def split(n: int, holdout: float, seed: int) -> tuple[list[int], list[int]]:
    """Trajectory indices for training and held-out scoring (at least one of each)."""
    if n < 2:
        raise ValueError(f"diagnose needs at least 2 trajectories (one to fit, one to score), got {n}")
    order = np.random.default_rng(seed).permutation(n)
    n_test = min(max(1, int(round(holdout * n))), n - 1)
    return sorted(order[n_test:].tolist()), sorted(order[:n_test].tolist())


def diagnose(logs: list[RobotLog], cfg: SysidRun, progress: bool = True, plan: PlanConfig | None = None) -> Diagnosis:
    """Run the rounds of naming on ``logs`` with the arm model of ``cfg.env`` (UR joints
    mapped by ``plan``)."""
    t0 = time.perf_counter()
    phases: dict[str, list[float]] = {}

    def timed(name: str, fn: Callable, *args: object) -> object:  # fn(*args), its span kept in phases
        start = time.perf_counter() - t0
        try:
            return fn(*args)
        finally:
            phases[name] = [round(start, 2), round(time.perf_counter() - t0, 2)]

    sc = cfg.sysid
    sim = ArmSim(cfg.env)
    ds = Dataset.of(logs, sim.dt, plan)
    tr_idx, te_idx = split(len(ds), sc.holdout, sc.seed)
    train, test = ds.subset(tr_idx), ds.subset(te_idx)
    base = parse_effects(cfg.env.robot.effects, len(PLANAR_JOINTS))
    local = threading.local()
    # the candidates' threads share the simulation threads out (more would queue behind each other)
    cores = cfg.env.sim.nthread or os.cpu_count() or 1
    worker_env = replace(cfg.env, sim=replace(cfg.env.sim, nthread=max(1, cores // sc.workers)))

    def tsim() -> ArmSim:  # a simulator per thread: a mujoco.batch serves one caller at a time
        if not hasattr(local, "sim"):
            local.sim = sim if threading.current_thread() is threading.main_thread() else ArmSim(worker_env)
        return local.sim

    problem = Problem(
        candidates=EFFECTS,
        fit=lambda eff, found, **kw: fit_effect(arm_residuals(train, tsim(), base, sc), eff, sc, found, **kw),
        heldout=lambda found: gap(test, tsim(), base + found, sc)[0],
        train_rss=lambda found: float((arm_residuals(train, tsim(), base + found, sc)([], np.zeros((0, 1)))
                                       ** 2).sum()),
        refit=lambda f: refit_frozen(arm_residuals(train, tsim(), base, sc), f, sc),
        workers=sc.workers,
        cost=lambda eff: fit_cost(eff, sc),
    )

    def finish(found: EffectList, fsim: ArmSim, progress: bool, stop: threading.Event | None = None) -> tuple:
        """What follows the rounds on the model ``base + found``: the simulated logs, the sparse
        regression of what is left and, when it finds structure, the learned actuator model."""
        _, qa_all, qda_all = gap(ds, fsim, base + found, sc)
        sparse = propose(ds, qda_all, tr_idx, te_idx, cfg.env.robot.qd_limit)
        net, g_net, info = None, None, {"trained": False}
        if not sc.learned.enabled:
            info["why"] = "sysid.learned.enabled is false"
        elif not any(j["counts"] for j in sparse["joints"].values()):
            info["why"] = "the sparse regression finds nothing left to explain on held-out logs"
        else:  # structure is left that no effect expressed: the fix of last resort
            net, g_net, info = learn_actuator(train, test, fsim, base + found, sc, progress, stop)
            if net is not None:
                _, qa_all, qda_all = gap(ds, fsim, base + found + [(net, np.zeros(0))], sc)
        return qa_all, qda_all, sparse, net, g_net, info

    # The last round can only add one effect, after which no round follows: what follows the rounds
    # starts beside it, in a thread with its own simulator, on the model as it stands (the learned
    # actuator's training is one core's work; the round's rollouts leave cores idle in between),
    # and is redone if that round names an effect.
    # The fold check of the named effects (folds.py) starts there too, for the same reason.
    ahead: list = []
    stop = threading.Event()
    memo: dict = {}  # the fold check's fits, which its redo after a last round that names an effect reuses

    def check(found: EffectList, rounds: list[Round]) -> dict | None:
        return fold_check(ds, lambda: ArmSim(worker_env), base, rounds, found, sc, memo) if sc.folds else None

    with ThreadPoolExecutor(max_workers=2) as pool:
        def before_last(found: EffectList, done: list[Round]) -> None:
            phases["last round"] = [round(time.perf_counter() - t0, 2)]
            ahead[:] = [found, pool.submit(timed, "what is left", finish, found, ArmSim(cfg.env), False, stop),
                        pool.submit(timed, "folds", check, found, done)]

        try:
            rounds, found, found_ci = timed("rounds", name_effects, problem, sc, len(PLANAR_JOINTS), progress,
                                            before_last)
        finally:
            if not ahead or ahead[0] is not found:
                stop.set()  # what ran ahead is no longer wanted (or the rounds failed)
        if ahead and ahead[0] is found:
            qa_all, qda_all, sparse, net, g_net, info = ahead[1].result()
            folds = ahead[2].result()
        else:  # both again on the final model, side by side
            left = pool.submit(timed, "what is left", finish, found, sim, False)
            folds = timed("folds", check, found, rounds)
            qa_all, qda_all, sparse, net, g_net, info = left.result()
    if "last round" in phases:
        phases["last round"].append(phases["rounds"][1])
    last = len(rounds)  # the rounds whose effects stand: up to the first the folds reject
    status = [r["status"] for r in folds["rounds"]] if folds is not None else []
    if "rejected" in status:
        last = status.index("rejected")
        found, found_ci = found[:last], found_ci[:last]
        qa_all, qda_all, sparse, net, g_net, info = timed("what is left, again", finish, found, sim, progress)
    gb = rounds[0].gap_before
    ga = g_net if net is not None else (rounds[last].gap_before if last < len(rounds) else rounds[-1].gap_after)
    _, qb_all, qdb_all = gap(ds, sim, base, sc)
    return Diagnosis(rounds, base, found, found_ci, [ds.logs[i].name for i in tr_idx],
                     [ds.logs[i].name for i in te_idx], where(ds, qb_all, qdb_all, sc),
                     where(ds, qa_all, qda_all, sc), gb, ga,
                     sims={"ds": ds, "before": (qb_all, qdb_all), "after": (qa_all, qda_all), "test": te_idx},
                     sparse=sparse, learned=net, learned_info=info, folds=folds, phases=phases)


def augmented_config(cfg: SysidRun, d: Diagnosis, actuator_model: str | Path | None = None) -> dict:
    """The config dict of the augmented model (``model.yaml``): ``cfg`` with the found effects
    (and the kept learned actuator model, saved at ``actuator_model``)."""
    data = cfg.to_dict()
    data["env"]["robot"]["effects"] = effects_to_config(d.base + d.found, len(PLANAR_JOINTS))
    if d.learned is not None:
        if actuator_model is None:
            raise ValueError("the diagnosis kept a learned actuator model: give the path it is saved at")
        data["env"]["robot"]["actuator_model"] = str(actuator_model)
    return data


def report(d: Diagnosis) -> dict:
    """``report.json``: effect, params with intervals, ranking, gaps, where."""
    status = [r["status"] for r in d.folds["rounds"]] if d.folds else []
    named = [{"effect": e.name, "params": e.to_dict(p, 3), "ci95": e.to_dict(c, 3)}
             | ({"folds": status[i]} if status else {})
             for i, ((e, p), c) in enumerate(zip(d.found, d.found_ci, strict=True))]
    first = named[0] if named else None
    return {
        "effect": first["effect"] if first else None,
        "params": {"values": first["params"], "ci95": first["ci95"]} if first else {},
        "effects": named,
        "ranking": d.rounds[0].ranking if d.rounds else [],
        "rounds": [{"ranking": r.ranking, "winner": r.winner.effect.name if r.winner else None,
                    "gap_before": r.gap_before.as_dict(), "gap_after": r.gap_after.as_dict()} for r in d.rounds],
        "gap_before": d.gap_before.as_dict(),
        "gap_after": d.gap_after.as_dict(),
        "gap_reduction": 1.0 - d.gap_after.combined / d.gap_before.combined if d.gap_before.combined > 0 else 0.0,
        "where": d.where_before,
        "where_after": d.where_after,
        "sparse_regression": d.sparse,
        "learned_actuator": d.learned_info,
        "train_logs": d.train,
        "heldout_logs": d.test,
        "folds": d.folds,
        "phases": d.phases,
    }


def summary_text(rep: dict) -> str:
    """A few lines for a human."""
    b, a = rep["gap_before"], rep["gap_after"]
    sparse = rep.get("sparse_regression", {}).get("summary")
    lines = named_lines(rep) + (fold_lines(rep["folds"]) if rep.get("folds") else [])
    lines += [f"sparse regression of what is left: {sparse}"] if sparse else []
    la = rep.get("learned_actuator") or {}
    if la.get("trained"):
        lines.append(f"learned actuator model: held-out gap {100 * la['heldout_improvement']:.1f} % smaller "
                     f"(threshold {100 * la['threshold']:.0f} %): " + ("kept; " + la["note"] if la["accepted"]
                                                                      else "not kept"))
    return "\n".join(lines + [
        f"held-out gap: position {b['pos_rms_rad']:.2e} -> {a['pos_rms_rad']:.2e} rad, velocity "
        f"{b['vel_rms_rad_s']:.2e} -> {a['vel_rms_rad_s']:.2e} rad/s ({100 * rep['gap_reduction']:.0f} % smaller)"])


def write_outputs(d: Diagnosis, cfg: SysidRun, out: str | Path) -> dict:
    """Write model.yaml, report.json and the plots into ``out``; return the report."""
    from np_throw.sysid.plots import plot_fit, plot_residuals

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    net_path = d.learned.save(out / "actuator_model.npz") if d.learned is not None else None
    rep = report(d)
    if net_path is not None:
        rep["learned_actuator"]["file"] = str(net_path)
    (out / "report.json").write_text(json.dumps(rep, indent=2))
    with (out / "model.yaml").open("w") as fh:
        fh.write("# Augmented model written by np_throw.sysid diagnose; load with --config\n")
        yaml.safe_dump(augmented_config(cfg, d, net_path), fh, sort_keys=False)
    s = d.sims
    worst = s["test"][int(np.argmax(d.gap_before.per_log))]
    plot_fit(s["ds"], s["before"], s["after"], worst, out / "fit_joints.png")
    plot_residuals(s["ds"], s["before"], s["after"], out / "residuals.png")
    return rep
