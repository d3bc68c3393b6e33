"""Fitting effect parameters to measured logs, and the gap between simulation and data.

The residual is (simulated - measured) / scale for joint positions and velocities at every
logged sample (``sysid.pos_scale``, ``sysid.vel_scale``). A fit first scans each candidate
coarsely, all scan points in one batched ``mujoco.batch`` rollout, then refines the best
point by Levenberg-Marquardt with box bounds (``levenberg_marquardt``): per iteration one
batched rollout for the finite-difference Jacobian and one that tries several damping
values at once. (``mujoco.minimize.least_squares`` evaluates one point per call and needed
5-10x more simulations on these few-parameter problems, whose residuals have small kinks
from interpolation and saturation.) Confidence
intervals come from the Gauss-Newton covariance, widened for the residuals' lag-1
autocorrelation (time series are not independent samples).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from np_throw.envs.config import PLANAR_JOINTS
from np_throw.envs.effects import Effect, Param
from np_throw.sysid.arm import ArmSim, EffectList
from np_throw.sysid.config import SysidConfig
from np_throw.sysid.dataset import Dataset

Z95 = 1.96
BOUND_FRACTION = 1e-3  # a parameter within this fraction of its range from a bound sits at the bound
WIDE_INTERVAL = 0.5  # an interval wider than this fraction of the value leaves it unidentified
CORRELATED = 0.8  # |r| at which two parameters are reported as traded against each other


@dataclass
class Fit:
    """A fitted candidate: its parameters and 95 % intervals (half widths), the refitted
    parameters of the effects found before it, and training residual statistics."""

    effect: Effect
    params: np.ndarray
    ci: np.ndarray
    found: EffectList  # the earlier effects with their parameters refitted jointly
    found_ci: list[np.ndarray]
    rss: float
    m: int  # residuals
    bic: float
    quality: dict | None = None  # fit_quality of all the fit's parameters
    joint: bool = True  # False: the found effects were held fixed (a screen)
    scan_best: np.ndarray | None = None  # the candidate's best scan point, where the refinement started
    scan_residual: np.ndarray | None = None  # the residual there (with the found effects as they were)


def split_columns(free: list[Effect], x: np.ndarray) -> EffectList:
    """Stacked parameter columns x [k, P] (or [k]) -> (effect, parameters [P, k_e]) per effect."""
    x = np.asarray(x, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    out, i = [], 0
    for eff in free:
        out.append((eff, x[i:i + eff.size(3)].T))
        i += eff.size(3)
    return out


def residuals(ds: Dataset, sim: ArmSim, base: EffectList, free: list[Effect], x: np.ndarray,
              cfg: SysidConfig) -> np.ndarray:
    """Residual matrix [m, P] for parameter columns x [k, P] of the ``free`` effects (their
    parameters stacked in order) on top of the fixed model ``base``."""
    x = np.asarray(x, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    effects = [(e, np.asarray(p)[None]) for e, p in base] + split_columns(free, x)
    q, qd = ds.simulate(sim, effects, x.shape[1])
    return ds.residual_vector(q, qd, cfg.pos_scale, cfg.vel_scale)


def bic(rss: float, m: int, k: int) -> float:
    """Bayesian information criterion of a Gaussian fit with k parameters."""
    return m * np.log(max(rss, 1e-300) / m) + k * np.log(m)


def _autocorr_inflation(r: np.ndarray) -> float:
    r = r - r.mean()
    denom = float(np.dot(r, r))
    rho = float(np.dot(r[1:], r[:-1]) / denom) if denom > 0 else 0.0
    rho = min(max(rho, 0.0), 0.99)
    return (1 + rho) / (1 - rho)


SCAN_COMBINATIONS = 64  # an effect of several parameters is also scanned on a grid of about this many points


def scan_points(effect: Effect, n_joints: int, count: int, prior: np.ndarray | None = None) -> np.ndarray:
    """Coarse scan [k, points]: the null and ``count`` values spread over each parameter's
    bounds together (per-joint parameters take the same value on every joint); for an effect of
    several parameters also a full grid of ``levels`` interior values each (``SCAN_COMBINATIONS``
    points), since their effects can cancel along the diagonal (a speed cap the excitation never
    reaches makes an acceleration limit beside it invisible). ``prior``: the effect's parameters
    fitted in an earlier round, which take the grid's place (that fit started from the grid)."""

    def column(fractions: tuple[float, ...]) -> np.ndarray:
        col = []
        for p, a in zip(effect.params, fractions, strict=True):
            col += [_spread(p, a)] * (n_joints if p.per_joint else 1)
        return np.array(col)

    n = len(effect.params)
    cols = [effect.null(n_joints)] + [column((a,) * n) for a in np.linspace(0.0, 1.0, count)]
    if prior is not None:
        cols.append(np.asarray(prior, dtype=np.float64))
    elif n > 1:
        levels = max(2, int(round(SCAN_COMBINATIONS ** (1.0 / n))))
        inner = (np.arange(levels) + 0.5) / levels
        cols += [column(c) for c in itertools.product(inner, repeat=n)]
    return np.stack(cols, axis=1)


def fit_cost(effect: Effect, cfg: SysidConfig) -> float:
    """A rough count of the parameter sets ``fit_effect`` simulates for ``effect`` alone (its scan,
    and ten Levenberg-Marquardt iterations of a Jacobian and three trials): what to start first
    when first-round fits run side by side."""
    grid = SCAN_COMBINATIONS if len(effect.params) > 1 else 1
    return cfg.scan_points + 1 + grid + 10 * (effect.size(3) + 3)


def _spread(p: Param, a: float) -> float:
    if p.lower > 0 and p.upper / p.lower > 20:  # wide positive ranges: log spacing
        return float(np.exp(np.log(p.lower) + a * (np.log(p.upper) - np.log(p.lower))))
    return float(p.lower + a * (p.upper - p.lower))


def _bounds(effect: Effect) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = effect.bounds(3)
    null = effect.null(3)
    return np.minimum(lo, null), np.maximum(hi, null)


Residuals = Callable[[list[Effect], np.ndarray], np.ndarray]  # (free effects, columns [k, P]) -> [m, P]


def stacked_bounds(free: list[Effect]) -> tuple[np.ndarray, np.ndarray]:
    """The bounds of the effects ``free``, their parameters stacked in order."""
    bounds = [_bounds(e) for e in free]
    return np.concatenate([b[0] for b in bounds]), np.concatenate([b[1] for b in bounds])


def arm_residuals(ds: Dataset, sim: ArmSim, base: EffectList, cfg: SysidConfig) -> Residuals:
    """The residual function of the arm model ``base`` on ``ds``."""
    return lambda free, x: residuals(ds, sim, base, free, x, cfg)


def fit_effect(resid: Residuals, effect: Effect, cfg: SysidConfig, found: EffectList = (), joint: bool = True,
               screen: Fit | None = None, prior: np.ndarray | None = None) -> Fit:
    """Fit ``effect`` on top of the effects ``found``: scan it with them fixed, then refine it by
    least squares, jointly with their parameters (``joint``) or with them fixed (a screen that
    costs a Jacobian of the candidate's parameters only). ``screen``: the screen fit of the same
    effect, whose scan the refinement starts from. ``prior``: the effect's fit of an earlier
    round, scanned in place of the grid (``scan_points``). ``resid`` evaluates the model (with
    its fixed part) for free effects."""
    found = list(found)
    fixed = np.concatenate([np.asarray(p, dtype=float) for _, p in found] + [np.zeros(0)])
    every = [e for e, _ in found] + [effect]

    def held(z: np.ndarray) -> np.ndarray:  # candidate columns z below the found effects' fixed parameters
        return np.concatenate([np.repeat(fixed[:, None], z.shape[1], axis=1), z], axis=0)

    if screen is None:
        grid = scan_points(effect, 3, cfg.scan_points, prior)
        r = resid(every, held(grid))
        best = int(np.argmin((r**2).sum(axis=0)))
        c0, r0 = grid[:, best], r[:, best]
    else:  # the joint refinement from the screen's start (not its end: that basin can trap it)
        c0, r0 = screen.scan_best, screen.scan_residual
    if joint:
        free, x0 = every, np.concatenate([fixed, c0])

        def fun(z: np.ndarray) -> np.ndarray:
            return resid(every, z)
    else:
        free, x0 = [effect], c0

        def fun(z: np.ndarray) -> np.ndarray:
            return resid(every, held(z))
    lo, hi = stacked_bounds(free)
    x, r, jac = levenberg_marquardt(fun, x0, lo, hi, cfg.max_iter, r0=r0)  # the scan simulated x0
    rss, m, k = float(r @ r), r.size, effect.size(3)
    s2 = rss / max(m - x.size, 1) * _autocorr_inflation(r)
    try:
        cov = s2 * np.linalg.pinv(jac.T @ jac)
    except np.linalg.LinAlgError:
        cov = np.diag(np.full(x.size, np.inf))
    ci = Z95 * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    parts = [(e, p[0]) for e, p in split_columns(free, x)]
    cis = [p[0] for _, p in split_columns(free, ci)]
    null = np.concatenate([e.null(3) for e in free])
    labels = [f"{e.name}.{lab}" for e in free for lab in e.labels(PLANAR_JOINTS)]
    quality = fit_quality(x, ci, cov, lo, hi, null, labels)
    if not joint:  # the found effects as they were (their intervals are not this fit's)
        parts = found + parts
        cis = [np.full(e.size(3), np.nan) for e, _ in found] + cis
    return Fit(effect, parts[-1][1], cis[-1], parts[:-1], cis[:-1], rss, m, bic(rss, m, k), quality, joint, c0, r0)


def fit_quality(x: np.ndarray, ci: np.ndarray, cov: np.ndarray, lo: np.ndarray, hi: np.ndarray, null: np.ndarray,
                labels: list[str]) -> dict:
    """What a careful engineer checks before trusting a fit: parameters at (within 0.1 % of the
    range of) a bound, parameters the data do not pin down (the 95 % interval covers the null,
    i.e. nominal, value or is wider than half the value) and pairs traded against each other
    (|correlation| >= 0.8)."""
    span = np.maximum(hi - lo, 1e-300)
    at_lo, at_hi = (x - lo) <= BOUND_FRACTION * span, (hi - x) <= BOUND_FRACTION * span
    at_bound = [{"param": lab, "value": float(v), "bound": "lower" if a else "upper",
                 "bound_value": float(lo_ if a else hi_)}
                for lab, v, a, b, lo_, hi_ in zip(labels, x, at_lo, at_hi, lo, hi, strict=True) if a or b]
    unidentified = [{"param": lab, "value": float(v), "ci95": float(c),
                     "why": "interval covers the nominal value" if abs(v - n) <= c
                     else "interval wider than half the value"}
                    for lab, v, c, n in zip(labels, x, ci, null, strict=True)
                    if abs(v - n) <= c or c > WIDE_INTERVAL * abs(v)]
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(sd, sd)
    pairs = [{"params": [labels[i], labels[j]], "r": float(corr[i, j])}
             for i in range(len(x)) for j in range(i + 1, len(x))
             if np.isfinite(corr[i, j]) and abs(corr[i, j]) >= CORRELATED]
    return {"at_bound": at_bound, "unidentified": unidentified, "correlated": pairs}


def refit_frozen(resid: Residuals, fit: Fit, cfg: SysidConfig) -> dict | None:
    """Refit ``fit`` with its unidentified parameters frozen at their null (nominal) values:
    what the identified ones become, and how much of the fit the frozen ones carried
    (training RSS ratio). None when every parameter is identified; empty ``params`` when none is."""
    if not fit.quality or not fit.quality["unidentified"]:
        return None
    free = [e for e, _ in fit.found] + [fit.effect]
    labels = [f"{e.name}.{lab}" for e in free for lab in e.labels(PLANAR_JOINTS)]
    frozen = {u["param"] for u in fit.quality["unidentified"]}
    keep = np.array([lab not in frozen for lab in labels])
    if not keep.any():
        return {"frozen": sorted(frozen), "params": {}, "rss_ratio": None}
    x_full = np.concatenate([np.asarray(p, dtype=float) for _, p in fit.found] + [fit.params])
    x_full = np.where(keep, x_full, np.concatenate([e.null(3) for e in free]))
    lo, hi = stacked_bounds(free)

    def fun(z: np.ndarray) -> np.ndarray:
        cols = np.repeat(x_full[:, None], z.shape[1], axis=1)
        cols[keep] = z
        return resid(free, cols)

    z, r, _ = levenberg_marquardt(fun, x_full[keep], lo[keep], hi[keep], cfg.max_iter)
    x_full[keep] = z
    return {"frozen": sorted(frozen), "params": {lab: float(v) for lab, v in zip(labels, x_full, strict=True)},
            "rss_ratio": float(r @ r) / max(fit.rss, 1e-300)}


def fd_jacobian(fun: Callable[[np.ndarray], np.ndarray], x: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                r: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The residual ``fun`` at x and its forward-difference Jacobian (per unit of x; steps of 1e-3
    of each parameter's range, inward at the upper bound). ``r``: the residual at x when the
    caller has it (else simulated in the same call as the steps)."""
    h = 1e-3 * (hi - lo)
    step = np.where(x + h <= hi, h, -h)
    if r is None:
        cols = fun(np.concatenate([x[:, None], x[:, None] + np.diag(step)], axis=1))
        r, moved = cols[:, 0], cols[:, 1:]
    else:
        moved = fun(x[:, None] + np.diag(step))
    return r, (moved - r[:, None]) / step[None]


def levenberg_marquardt(fun: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, lo: np.ndarray,
                        hi: np.ndarray, max_iter: int, rel_tol: float = 1e-5,
                        dampings: tuple[float, ...] = (1e-4, 1e-2, 1.0),
                        r0: np.ndarray | None = None, jac0: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Minimize ||fun(x)||^2 within [lo, hi]; ``fun`` maps columns [k, P] to residuals [m, P].
    ``r0``: the residual at x0 when the caller has it (x0 within the bounds). ``jac0``: a
    Jacobian at or near x0 (per unit of x), used in every iteration instead of finite
    differences: a chord method, for refinements that start near the optimum (an iteration then
    costs its trial steps only; it stops by the same rule).

    Works in coordinates scaled to the bounds. Returns x, the residual at x and the Jacobian
    used last (per unit of x)."""
    span = hi - lo
    k = len(x0)
    x = np.clip(np.asarray(x0, dtype=np.float64), lo, hi)
    reuse = r0 is not None and np.array_equal(x, x0)
    r = np.asarray(r0, dtype=np.float64) if reuse else fun(x[:, None])[:, 0]
    cost = float(r @ r)
    jac = np.zeros((r.size, k)) if jac0 is None else jac0
    for _ in range(max_iter):
        if jac0 is None:
            _, jac = fd_jacobian(fun, x, lo, hi, r)
        js = jac * span[None]  # Jacobian in scaled coordinates
        g, hess = js.T @ r, js.T @ js
        scale = max(float(np.trace(hess)) / k, 1e-12)
        for boost in (1.0, 1e3):  # when no damping helps, retry with much shorter steps
            trials = [np.clip(x - np.linalg.solve(hess + mu * boost * scale * np.eye(k), g) * span, lo, hi)
                      for mu in dampings]
            cols = np.stack(trials, axis=1)
            rt = fun(cols)
            costs = (rt**2).sum(axis=0)
            best = int(np.argmin(costs))
            if costs[best] < cost:
                break
        if costs[best] >= cost:
            break
        moved = np.max(np.abs(cols[:, best] - x) / span)
        gain = (cost - costs[best]) / max(cost, 1e-300)
        x, r, cost = cols[:, best], rt[:, best], float(costs[best])
        if gain < rel_tol or moved < 1e-6:
            break
    return x, r, jac


@dataclass
class Gap:
    """RMS differences between simulation and measurement."""

    pos_rms: float  # rad
    vel_rms: float  # rad/s
    combined: float  # RMS of the normalized residual (what the fits minimize)
    per_log: np.ndarray  # combined, per log

    def as_dict(self) -> dict[str, float]:
        """JSON form."""
        return {"pos_rms_rad": self.pos_rms, "vel_rms_rad_s": self.vel_rms, "combined": self.combined}


def gap(ds: Dataset, sim: ArmSim, effects: EffectList, cfg: SysidConfig) -> tuple[Gap, np.ndarray, np.ndarray]:
    """The gap of model ``effects`` on ``ds``, and the simulated q, qd [L, n, 3] at the samples."""
    q, qd = ds.simulate(sim, [(e, np.asarray(p)[None]) for e, p in effects], 1)
    q, qd = q[0], qd[0]
    eq, eqd = ds.errors(q, qd)
    m = ds.mask
    per_log = np.sqrt(((eq / cfg.pos_scale) ** 2 + (eqd / cfg.vel_scale) ** 2).sum(axis=(1, 2))
                      / (2 * 3 * np.maximum(m.sum(axis=1), 1)))
    comb = float(np.sqrt((((eq[m] / cfg.pos_scale) ** 2).sum() + ((eqd[m] / cfg.vel_scale) ** 2).sum())
                         / (2 * eq[m].size)))
    g = Gap(float(np.sqrt((eq[m] ** 2).mean())), float(np.sqrt((eqd[m] ** 2).mean())), comb, per_log)
    return g, q, qd
