"""Physics timestep convergence study.

    python -m np_throw.tools.timestep_study --throws 128 --out docs/timestep_study.json

Random throws (the scripted profile of ``np_throw.envs.scripted`` with each segment's jerk
perturbed by U(-0.1, 0.1), Table I objects and initial joints, a target elevation from
U(0, 1) m) are simulated at each candidate timestep and at a 2 kHz reference. The goal is
met when, over the throws that are clean in the reference (released once, upwards), the
95th percentile of the release-velocity error is within 2 % and that of the crossing-point
error within 2 cm. Throws that hop, tumble or slide off the tray are chaotic (they differ
between 2 and 4 kHz as much as between 1 and 2 kHz) and are reported separately.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from np_throw.cli import run_main
from np_throw.envs import make_env, sampling
from np_throw.envs.config import load_env_config
from np_throw.envs.scripted import THROW_SEGMENTS, run_profile

CANDIDATES = (1 / 120, 1 / 240, 1 / 360, 1 / 500, 1 / 600, 1 / 1000)
FINER = 1 / 4000  # compared with the reference too: how converged the reference itself is
REFERENCE = 1 / 2000
PERTURB = 0.1


def throw_set(n: int, seed: int) -> dict[str, torch.Tensor]:
    """The random throws: segments [n, S, 3] and configurations."""
    cfg = load_env_config(None)
    g = torch.Generator().manual_seed(seed)
    seg = (THROW_SEGMENTS + PERTURB * (2 * torch.rand(n, *THROW_SEGMENTS.shape, generator=g) - 1)).clamp(-1, 1)
    obj = sampling.sample_objects(cfg, n, g)
    target = sampling.sample_targets(cfg, n, g)
    target[:, 1] = torch.rand(n, generator=g, dtype=torch.float64)
    return {
        "segments": seg,
        "q0": sampling.sample_joints(cfg, n, g),
        "target": target,
        "object": torch.stack([obj[f] for f in sampling.OBJECT_FIELDS], -1),
    }


def simulate(dt: float, throws: dict[str, torch.Tensor], steps: int) -> dict[str, np.ndarray]:
    """Release velocity, crossing point and flags of every throw at timestep dt."""
    n = throws["segments"].shape[0]
    env = make_env(num_envs=n, normalize=False, overrides=[f"env.sim.timestep={dt!r}"])
    t = time.perf_counter()
    out = run_profile(env, throws["segments"], steps, q0=throws["q0"], target=throws["target"],
                      object=throws["object"])["outcome"]
    wall = time.perf_counter() - t
    return {
        "release_vel": out["release_vel"].numpy().astype(np.float64),
        "cross_x": out["cross_x"].squeeze(-1).numpy().astype(np.float64),
        "valid": ((out["crossed"] > 0) & (out["released"] > 0)).squeeze(-1).numpy(),
        # clean: one release, upwards (no hopping, tumbling or sliding off the tray)
        "clean": ((out["num_releases"] == 1).squeeze(-1) & (out["release_vel"][:, 1] > 0)).numpy(),
        "wall_s": np.array(wall),
    }


def compare(res: dict[str, np.ndarray], ref: dict[str, np.ndarray], clean_only: bool = True) -> dict[str, float]:
    """Error statistics of one timestep against the reference (over the reference's clean
    throws, or over all that crossed in both runs)."""
    ok = res["valid"] & ref["valid"] & (ref["clean"] if clean_only else True)
    dv = np.linalg.norm(res["release_vel"] - ref["release_vel"], axis=1)
    rel = dv / np.maximum(np.linalg.norm(ref["release_vel"], axis=1), 1e-6)
    dx = np.abs(res["cross_x"] - ref["cross_x"])
    disagree = int((res["valid"] != ref["valid"]).sum())
    return {
        "throws_compared": int(ok.sum()),
        "valid_disagreements": disagree,
        "release_vel_rel_err_p50": float(np.median(rel[ok])),
        "release_vel_rel_err_p95": float(np.quantile(rel[ok], 0.95)),
        "release_vel_rel_err_max": float(rel[ok].max()),
        "cross_err_m_p50": float(np.median(dx[ok])),
        "cross_err_m_p95": float(np.quantile(dx[ok], 0.95)),
        "cross_err_m_max": float(dx[ok].max()),
        "wall_s": float(res["wall_s"]),
    }


def main() -> None:
    """Run the study and print one line per timestep."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--throws", type=int, default=256)
    p.add_argument("--steps", type=int, default=40, help="policy steps per throw")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("docs/timestep_study.json"))
    args = p.parse_args()
    throws = throw_set(args.throws, args.seed)
    ref = simulate(REFERENCE, throws, args.steps)
    print(f"reference dt=1/{round(1 / REFERENCE)}: {int(ref['valid'].sum())}/{args.throws} throws crossed, "
          f"{int((ref['valid'] & ref['clean']).sum())} of them clean")
    rows = []
    for dt in CANDIDATES:
        res = simulate(dt, throws, args.steps)
        stats = compare(res, ref)
        stats["all_throws"] = compare(res, ref, clean_only=False)
        stats["dt"] = dt
        stats["rate_hz"] = round(1 / dt)
        stats["passes"] = bool(stats["release_vel_rel_err_p95"] <= 0.02 and stats["cross_err_m_p95"] <= 0.02)
        rows.append(stats)
        pct = {k: 100 * stats[k] for k in stats if isinstance(stats[k], float)}
        print(f"dt=1/{stats['rate_hz']:<5d} vel err p50 {pct['release_vel_rel_err_p50']:6.2f} % "
              f"p95 {pct['release_vel_rel_err_p95']:6.2f} %  cross err p50 {pct['cross_err_m_p50']:6.2f} cm "
              f"p95 {pct['cross_err_m_p95']:6.2f} cm  max {pct['cross_err_m_max']:6.2f} cm  "
              f"n={stats['throws_compared']}  {'PASS' if stats['passes'] else 'fail'}  ({stats['wall_s']:.1f} s)")
    finer = compare(simulate(FINER, throws, args.steps), ref)
    print(f"finer dt=1/{round(1 / FINER)} vs reference: vel err p50 {100 * finer['release_vel_rel_err_p50']:.2f} % "
          f"p95 {100 * finer['release_vel_rel_err_p95']:.2f} %, cross err p50 {100 * finer['cross_err_m_p50']:.2f} cm "
          f"p95 {100 * finer['cross_err_m_p95']:.2f} cm")
    passing = [r for r in rows if r["passes"]]
    chosen = max(passing, key=lambda r: r["dt"]) if passing else None
    result = {"reference_dt": REFERENCE, "throws": args.throws, "candidates": rows, "finer_vs_reference": finer,
              "chosen_dt": None if chosen is None else chosen["dt"]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print("chosen timestep:", "none passes" if chosen is None else f"1/{chosen['rate_hz']} s")


if __name__ == "__main__":
    run_main(main)
