"""The paper's actuator identification (Section IV-B): stiffness and damping per joint.

Many simulations run side by side in one ``mujoco.batch`` rollout, each with different
stiffness and damping scales per joint (log-uniform within [1/f, f] of the starting
model); the set with the least weighted position + velocity error is kept and refined by
the same box-bounded Levenberg-Marquardt as the effect fits (fitting.py).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from np_throw.envs.config import PLANAR_JOINTS
from np_throw.envs.effects import ServoGains, parse_effects
from np_throw.planning.config import PlanConfig
from np_throw.sysid.arm import ArmSim
from np_throw.sysid.config import SysidRun
from np_throw.sysid.dataset import Dataset
from np_throw.sysid.fitting import Gap, gap, levenberg_marquardt, residuals
from np_throw.sysid.logs import RobotLog


@dataclass
class GainFit:
    """Identified gains and the gap before and after."""

    stiffness: list[float]
    damping: list[float]
    gap_before: Gap
    gap_after: Gap
    best_sample_cost: float
    final_cost: float


def fit_gains(logs: list[RobotLog], cfg: SysidRun, plan: PlanConfig | None = None) -> GainFit:
    """Identify per-joint stiffness and damping of ``cfg.env.robot`` on ``logs``."""
    sc = cfg.sysid
    sim = ArmSim(cfg.env)
    ds = Dataset.of(logs, sim.dt, plan)
    base = parse_effects(cfg.env.robot.effects, len(PLANAR_JOINTS))
    eff = ServoGains()
    f = sc.gain_factor
    rng = np.random.default_rng(sc.seed)
    k = eff.size(3)
    samples = np.exp(rng.uniform(-np.log(f), np.log(f), (k, sc.gain_samples)))
    samples[:, 0] = 1.0  # the starting model is one of the candidates
    costs = np.concatenate([(residuals(ds, sim, base, [eff], chunk, sc) ** 2).sum(axis=0)
                            for chunk in np.array_split(samples, max(1, sc.gain_samples // 32), axis=1)])
    best = samples[:, int(np.argmin(costs))]
    lo, hi = np.full(k, 1.0 / f), np.full(k, f)
    x, r, _ = levenberg_marquardt(lambda z: residuals(ds, sim, base, [eff], z, sc), best, lo, hi, sc.max_iter)
    before = gap(ds, sim, base, sc)[0]
    after = gap(ds, sim, base + [(eff, x)], sc)[0]
    kp = (np.asarray(cfg.env.robot.stiffness) * x[:3]).tolist()
    kd = (np.asarray(cfg.env.robot.damping) * x[3:]).tolist()
    return GainFit(kp, kd, before, after, float(costs.min()), float(r @ r))


def identified_config(cfg: SysidRun, fit: GainFit) -> SysidRun:
    """``cfg`` with the identified gains."""
    out = copy.deepcopy(cfg)
    out.env.robot.stiffness = [float(v) for v in fit.stiffness]
    out.env.robot.damping = [float(v) for v in fit.damping]
    return out.validate()
