"""The object gap: ``python -m np_throw.sysid diagnose-throws --measured THROWS.csv --out DIR``.

THROWS.csv has one row per executed throw, columns ``THROW_COLUMNS``: the command trajectory
that was sent (a ``trajectory.csv`` as ``plan`` exports it, path relative to THROWS.csv), the
object model as the policy was told it (``width``, ``height``, ``mass``, ``mu_s``, ``mu_k``),
and the measured horizontal position ``crossing_x`` (m, from the robot base) where the
object's centre came down through the height ``crossing_z`` (m) — a basket rim, or the floor
plus half the object's height for a landing point.

Each throw is replayed in the full throwing model (``make_sim``: arm, tray and object, the
commands upsampled to the physics rate), many parameter sets side by side; the candidates of
``OBJECT_EFFECTS`` (dynamic / static friction error, restitution, air drag) are named by the
same held-out rounds as the arm diagnosis (``naming.py``). The fix is written as object
corrections in ``model.yaml`` (``env.object.mu_k_scale`` and friends), which the env applies.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import yaml  # noqa: E402

from np_throw.envs.config import EnvConfig, config_limits  # noqa: E402
from np_throw.envs.effects import Effect, Param  # noqa: E402
from np_throw.envs.physics import SimBase, make_sim  # noqa: E402
from np_throw.planning.config import PlanConfig  # noqa: E402
from np_throw.sysid.config import SysidRun  # noqa: E402
from np_throw.sysid.dataset import hermite  # noqa: E402
from np_throw.sysid.diagnose import split  # noqa: E402
from np_throw.sysid.fitting import fit_effect, split_columns  # noqa: E402
from np_throw.sysid.logs import LogError  # noqa: E402
from np_throw.sysid.naming import Problem, name_effects, named_lines  # noqa: E402
from np_throw.tables import read_csv  # noqa: E402
from np_throw.ur5e import UR_PLANAR, read_trajectory, ur_to_planar  # noqa: E402

THROW_COLUMNS = ["trajectory", "width", "height", "mass", "mu_s", "mu_k", "crossing_z", "crossing_x"]
OBJECT_FIELDS = ("width", "height", "mass", "mu_s", "mu_k")
POS_SCALE = 0.05  # m; residual = (simulated - measured crossing) / POS_SCALE


class ObjectEffect(Effect):
    """A correction of the object model: one ``ObjectConfig`` field, set per simulation."""

    kind = "object"
    field: str  # the ObjectConfig / SimBase attribute it sets

    def apply_sim(self, sim: SimBase, p: np.ndarray) -> None:
        """Write the per-simulation values p [N, 1] (before ``set_objects``)."""
        getattr(sim, self.field)[:] = p[:, 0]


OBJECT_EFFECTS: dict[str, type[ObjectEffect]] = {}


def register_object(cls: type[ObjectEffect]) -> type[ObjectEffect]:
    """Class decorator adding an object effect to ``OBJECT_EFFECTS``."""
    OBJECT_EFFECTS[cls.name] = cls
    return cls


@register_object
class DynamicFrictionError(ObjectEffect):
    """The real sliding friction is ``mu_k_scale`` times the object's mu_k."""

    name = "dynamic_friction"
    summary = "dynamic friction error (the paper's finding)"
    field = "mu_k_scale"
    params = (Param("mu_k_scale", 0.25, 4.0, 1.0, "x"),)


@register_object
class StaticFrictionError(ObjectEffect):
    """The real static friction is ``mu_s_scale`` times the object's mu_s."""

    name = "static_friction"
    summary = "static friction error"
    field = "mu_s_scale"
    params = (Param("mu_s_scale", 0.25, 4.0, 1.0, "x"),)


@register_object
class Restitution(ObjectEffect):
    """The object's contacts bounce back with coefficient ``restitution``."""

    name = "restitution"
    summary = "contact restitution"
    field = "restitution"
    params = (Param("restitution", 0.0, 0.9, 0.0, "-"),)


@register_object
class AirDrag(ObjectEffect):
    """Quadratic air drag F = -drag |v| v on the object."""

    name = "air_drag"
    summary = "quadratic air drag"
    field = "drag"
    params = (Param("drag", 0.0, 0.5, 0.0, "N s^2/m^2"),)


@dataclass
class Throw:
    """One executed throw: the planar command stream, the object, the measured crossing."""

    name: str
    time: np.ndarray  # [T] s
    q: np.ndarray  # [T, 3] planar command
    qd: np.ndarray
    obj: dict[str, float]
    crossing_z: float
    crossing_x: float
    trajectory: str = ""  # the file of the command trajectory (read_throws)


MEASURED = ("crossing_x",)  # the columns a throw's measurement fills (the others are inputs)


def read_throws(path: str | Path, plan: PlanConfig | None = None, cfg: EnvConfig | None = None,
                checked: list[dict] | None = None) -> list[Throw]:
    """THROWS.csv -> throws; errors name the file and line. With ``cfg``, each object field must
    lie within its physical range under it (``config_limits``: the width within the tray's).
    With a ``checked`` list, the quality check of the measurements: a throw whose measured
    crossing is missing (not a finite number: the object was not seen) or that repeats an
    earlier row is dropped instead of refusing the file, and every throw gets an entry appended
    to ``checked`` (file, line, action ``kept`` or ``dropped``, what was found); the inputs
    (trajectory, object, crossing height) are still checked strictly."""
    path = Path(path)
    limits = config_limits(cfg) if cfg is not None else {}
    try:
        df = read_csv(path, "throws", rows=False)
    except (ValueError, FileNotFoundError) as err:
        raise LogError(str(err)) from None
    missing = [c for c in THROW_COLUMNS if c not in df.columns]
    extra = [c for c in df.columns if c not in THROW_COLUMNS]
    if missing or extra:
        raise LogError(f"{path}:1: columns do not match {THROW_COLUMNS}: missing {missing}, extra {extra}")
    if df.empty:
        raise LogError(f"{path}: throws file has a header but no rows (one row per executed throw)")
    plan = plan or PlanConfig()
    out = []
    seen: dict[tuple, int] = {}
    for i, row in df.iterrows():
        line = int(i) + 2
        dropped = ""
        for c in THROW_COLUMNS[1:]:
            v = pd.to_numeric(row[c], errors="coerce")
            if not np.isfinite(v):
                if checked is None or c not in MEASURED:
                    raise LogError(f"{path}:{line}: {c} is not a finite number: {row[c]!r}")
                dropped = f"{c} = {row[c]!r} is not a finite number (the object was not measured)"
        key = tuple(str(row[c]).strip() for c in THROW_COLUMNS)
        if checked is not None and not dropped and key in seen:
            dropped = f"the same throw as line {seen[key]} (a repeated row)"
        seen.setdefault(key, line)
        if dropped:
            checked.append({"file": str(path), "line": line, "action": "dropped", "found": dropped})
            continue
        for c in OBJECT_FIELDS:
            lo, hi = limits.get(c, (-np.inf, np.inf))
            v = float(row[c])
            if not lo <= v <= hi:
                why = " (the tray's width)" if c == "width" and v > hi else ""
                raise LogError(f"{path}:{line}: {c} = {v:g} is outside its physical range [{lo:g}, {hi:g}]{why}")
        traj_path = (path.parent / str(row["trajectory"])).resolve()
        try:
            traj = read_trajectory(traj_path)
        except (ValueError, FileNotFoundError) as err:
            raise LogError(f"{path}:{line}: trajectory {row['trajectory']!r}: {err}") from None
        if checked is not None:
            checked.append({"file": str(path), "line": line, "action": "kept", "found": ""})
        out.append(Throw(f"{path.stem}:{line}", traj.time - traj.time[0], ur_to_planar(traj.q, plan),
                         traj.qd[:, list(UR_PLANAR)], {f: float(row[f]) for f in OBJECT_FIELDS},
                         float(row["crossing_z"]), float(row["crossing_x"]), str(traj_path)))
    return out


def write_throws(path: str | Path, throws: list[Throw], trajectory_files: list[str]) -> None:
    """Write THROWS.csv rows for ``throws`` (their trajectories already written to the files)."""
    rows = [{"trajectory": f, **t.obj, "crossing_z": t.crossing_z, "crossing_x": t.crossing_x}
            for t, f in zip(throws, trajectory_files, strict=True)]
    pd.DataFrame(rows, columns=THROW_COLUMNS).to_csv(path, index=False, float_format="%.9g")


class ThrowSim:
    """Replays throws in the full model, for many parameter sets at once."""

    def __init__(self, cfg: EnvConfig, throws: list[Throw]):
        self.cfg = cfg
        self.throws = throws
        dt = cfg.sim.timestep
        per = max(1, int(round(cfg.sim.switch_period / dt)))
        k = max(int(np.ceil(t.time[-1] / dt)) + 1 for t in throws)
        k = int(np.ceil(k / per) * per)
        grid = (np.arange(k) + 1) * dt  # physics step i tracks the command at its end, as the env's substeps do
        refs = [hermite(t.time, t.q, t.qd, grid) for t in throws]
        self.q0 = np.stack([t.q[0] for t in throws])  # the stream's first sample: the arm at rest there
        self.q_ref = np.stack([r[0] for r in refs])
        self.qd_ref = np.stack([r[1] for r in refs])
        self.z = np.array([t.crossing_z for t in throws])
        self.x_meas = np.array([t.crossing_x for t in throws])
        self._sims: dict[int, SimBase] = {}

    def crossing(self, effects: list[tuple[ObjectEffect, np.ndarray]], num_sets: int) -> np.ndarray:
        """Simulated crossing x [num_sets, n_throws] (the last x when the object never crosses)."""
        n = len(self.throws)
        total = n * num_sets
        if total not in self._sims:
            self._sims[total] = make_sim(self.cfg, total)
        sim = self._sims[total]
        ids = np.arange(total)
        for attr in ("mu_s_scale", "mu_k_scale", "restitution", "drag"):
            getattr(sim, attr)[:] = getattr(self.cfg.object, attr)
        for eff, p in effects:
            eff.apply_sim(sim, np.repeat(np.broadcast_to(p, (num_sets, eff.size(3))), n, axis=0))
        objs = {f: np.tile([t.obj[f] for t in self.throws], num_sets) for f in OBJECT_FIELDS}
        sim.set_objects(ids, objs)
        sim.reset(ids, np.tile(self.q0, (num_sets, 1)))  # also clears the drag forces
        rec, _ = sim.step(np.tile(self.q_ref, (num_sets, 1, 1)), np.tile(self.qd_ref, (num_sets, 1, 1)))
        x = crossing_x(rec.obj_pos, rec.tray_contact, np.tile(self.z, num_sets))
        return x.reshape(num_sets, n)


def crossing_x(obj_pos: np.ndarray, on_tray: np.ndarray, z_c: np.ndarray) -> np.ndarray:
    """x where the object (off the tray) first comes down through z_c; [N]. obj_pos [N, T, 3]."""
    x, z = obj_pos[..., 0], obj_pos[..., 1]
    off = ~on_tray[:, 1:] & ~on_tray[:, :-1]
    down = (z[:, :-1] >= z_c[:, None]) & (z[:, 1:] < z_c[:, None]) & off
    has = down.any(axis=1)
    k = np.argmax(down, axis=1)
    rows = np.arange(len(x))
    z0, z1 = z[rows, k], z[rows, k + 1]
    f = np.where(z0 != z1, (z0 - z_c) / np.where(z0 != z1, z0 - z1, 1.0), 0.0)
    xc = x[rows, k] + f * (x[rows, k + 1] - x[rows, k])
    return np.where(has, xc, x[:, -1])


@dataclass
class ThrowGap:
    """RMS crossing error over throws."""

    rms_m: float
    combined: float
    per_log: np.ndarray  # |error| per throw, m

    def as_dict(self) -> dict[str, float]:
        """JSON form."""
        return {"crossing_rms_m": self.rms_m, "combined": self.combined}


def _gap(sim: ThrowSim, effects: list) -> ThrowGap:
    err = sim.crossing([(e, np.asarray(p)[None]) for e, p in effects], 1)[0] - sim.x_meas
    rms = float(np.sqrt(np.mean(err**2)))
    return ThrowGap(rms, rms / POS_SCALE, np.abs(err))


def _residuals(sim: ThrowSim, free: list[Effect], x: np.ndarray) -> np.ndarray:
    effects = split_columns(free, x)
    num = effects[0][1].shape[0] if effects else 1
    return ((sim.crossing(effects, num) - sim.x_meas[None]) / POS_SCALE).T


def diagnose_throws(throws: list[Throw], cfg: SysidRun, out: str | Path, progress: bool = True) -> dict:
    """Name the missing object effect, write model.yaml, report.json and throws.png; return the report."""
    sc = dataclasses.replace(cfg.sysid, scan_points=cfg.sysid.throw_scan_points)
    tr_idx, te_idx = split(len(throws), sc.holdout, sc.seed)
    train = ThrowSim(cfg.env, [throws[i] for i in tr_idx])
    test = ThrowSim(cfg.env, [throws[i] for i in te_idx])
    problem = Problem(
        candidates=OBJECT_EFFECTS,
        fit=lambda eff, found, **kw: fit_effect(lambda free, x: _residuals(train, free, x), eff, sc, found, **kw),
        heldout=lambda found: _gap(test, found),
        train_rss=lambda found: float((_residuals(train, [e for e, _ in found],
                                                  np.concatenate([p for _, p in found] + [np.zeros(0)])) ** 2).sum()),
    )
    rounds, found, found_ci = name_effects(problem, sc, 3, progress)
    allsim = ThrowSim(cfg.env, throws)
    before = allsim.crossing([], 1)[0]
    after = allsim.crossing([(e, np.asarray(p)[None]) for e, p in found], 1)[0]
    g0, g1 = rounds[0].gap_before, rounds[-1].gap_after
    named = [{"effect": e.name, "params": e.to_dict(p, 3), "ci95": e.to_dict(c, 3)}
             for (e, p), c in zip(found, found_ci, strict=True)]
    rep = {
        "effect": named[0]["effect"] if named else None,
        "params": {"values": named[0]["params"], "ci95": named[0]["ci95"]} if named else {},
        "effects": named,
        "ranking": rounds[0].ranking if rounds else [],
        "rounds": [{"ranking": r.ranking, "winner": r.winner.effect.name if r.winner else None} for r in rounds],
        "gap_before": g0.as_dict(), "gap_after": g1.as_dict(),
        "gap_reduction": 1.0 - g1.rms_m / g0.rms_m if g0.rms_m > 0 else 0.0,
        "where": _where(throws, before),
        "train_throws": [throws[i].name for i in tr_idx], "heldout_throws": [throws[i].name for i in te_idx],
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = cfg.to_dict()
    for e, p in found:
        data["env"]["object"][e.field] = float(p[0])
    with (out / "model.yaml").open("w") as fh:
        fh.write("# Object model corrections written by np_throw.sysid diagnose-throws; load with --config\n")
        yaml.safe_dump(data, fh, sort_keys=False)
    (out / "report.json").write_text(json.dumps(rep, indent=2))
    _plot(throws, before, after, out / "throws.png")
    return rep


def _where(throws: list[Throw], x_sim: np.ndarray) -> dict:
    """How the crossing error relates to the object: per-field correlation and the worst throws."""
    err = x_sim - np.array([t.crossing_x for t in throws])
    corr = {}
    for f in OBJECT_FIELDS:
        v = np.array([t.obj[f] for t in throws])
        corr[f] = float(np.corrcoef(v, err)[0, 1]) if v.std() > 0 and err.std() > 0 else 0.0
    worst = np.argsort(-np.abs(err))[:5]
    key = max(corr, key=lambda k: abs(corr[k]))
    return {
        "mean_error_m": float(err.mean()), "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "correlation_with_error": corr,
        "worst": [{"throw": throws[i].name, "error_m": float(err[i]), **throws[i].obj} for i in worst],
        "summary": (f"simulated crossings are {abs(err.mean()):.2f} m {'long' if err.mean() > 0 else 'short'} on "
                    f"average; the error correlates most with {key} (r = {corr[key]:+.2f})"),
    }


def _plot(throws: list[Throw], before: np.ndarray, after: np.ndarray, path: Path) -> None:
    meas = np.array([t.crossing_x for t in throws])
    mu_k = np.array([t.obj["mu_k"] for t in throws])
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    lim = [min(meas.min(), before.min(), after.min()) - 0.1, max(meas.max(), before.max(), after.max()) + 0.1]
    ax[0].plot(lim, lim, "k--", lw=0.8)
    ax[0].plot(meas, before, "o", color="tab:red", label="model before")
    ax[0].plot(meas, after, "o", color="tab:green", label="model after")
    ax[0].set_xlabel("measured crossing x [m]")
    ax[0].set_ylabel("simulated crossing x [m]")
    ax[0].legend()
    ax[1].plot(mu_k, before - meas, "o", color="tab:red", label="before")
    ax[1].plot(mu_k, after - meas, "o", color="tab:green", label="after")
    ax[1].axhline(0, color="k", lw=0.8)
    ax[1].set_xlabel("object mu_k (as told)")
    ax[1].set_ylabel("crossing error [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def throws_summary(rep: dict) -> str:
    """A few lines for a human."""
    b, a = rep["gap_before"]["crossing_rms_m"], rep["gap_after"]["crossing_rms_m"]
    return "\n".join(named_lines(rep) + [
        f"held-out crossing error: {b:.3f} -> {a:.3f} m RMS ({100 * rep['gap_reduction']:.0f} % smaller)"])


def synthetic_throws(cfg: EnvConfig, n: int, seed: int, truth: list[tuple[ObjectEffect, np.ndarray]] = (),
                     noise: float = 0.01, plan: PlanConfig | None = None) -> tuple[list[Throw], list]:
    """``n`` "measured" throws for testing: the scripted throw profile (``envs.scripted``) at
    random strengths on random objects, replayed with the hidden object effects ``truth``, the
    crossing of z = 0.5 m measured with Gaussian noise (m). Returns the throws and their UR
    trajectories (to write with ``np_throw.ur5e.write_trajectory``)."""
    import torch

    from np_throw.envs.scripted import SEGMENT_STEPS, THROW_SEGMENTS
    from np_throw.planning.trajectory import upsample

    rng = np.random.default_rng(seed)
    plan = plan or PlanConfig()
    strength = rng.uniform(0.75, 1.0, n)
    actions = torch.repeat_interleave(THROW_SEGMENTS, SEGMENT_STEPS, dim=0).numpy()[None] * strength[:, None, None]
    q0 = np.tile(np.asarray(cfg.robot.home), (n, 1))
    trajs = upsample(q0, actions, cfg, plan)
    mu_s = rng.uniform(0.3, 1.0, n)
    objs = [{"width": rng.uniform(0.06, 0.14), "height": rng.uniform(0.05, 0.12), "mass": rng.uniform(0.2, 0.8),
             "mu_s": mu_s[i], "mu_k": rng.uniform(0.2, 1.0) * mu_s[i]} for i in range(n)]
    throws = [Throw(f"synthetic:{i}", tr.time, ur_to_planar(tr.q, plan), tr.qd[:, list(UR_PLANAR)], objs[i], 0.5, 0.0)
              for i, tr in enumerate(trajs)]
    x = ThrowSim(cfg, throws).crossing([(e, np.asarray(p)[None]) for e, p in truth], 1)[0]
    for t, xi in zip(throws, x, strict=True):
        t.crossing_x = float(xi + rng.normal(0.0, noise))
    return throws, trajs
