"""Cross-entropy search for open-loop throwing profiles (see np_throw.envs.scripted).

    python -m np_throw.tools.find_throw --iters 8 --pop 256
    python -m np_throw.tools.find_throw --segments 8 --pop 512 --iters 12 --q0 0 1.571 -1.571 --target-z 0.25
    python -m np_throw.tools.find_throw --configs 128 --pop 64 --iters 12 --segments 12 --out runs/reach.csv \\
        env.target.r=[2.5,3.5]

Single mode (no ``--configs``): maximizes how far a box (default 10 cm, 0.5 kg, mu 0.6)
thrown from ``--q0`` (default the home pose) crosses the elevation ``--target-z``, minus 1.5 m
for a throw that is not clean (more than one release, or released downwards;
``--allow-unclean`` drops this) and 2 m per m/s of end-effector speed above 5 m/s. The first
form found ``THROW_SEGMENTS``; the second is a reach check (how far the simulated robot can
throw at all from a given start).

Per-configuration mode (``--configs N``): N configurations drawn from the env's sampling
ranges (``--config``'s env, default the paper's Table I; ``env.key=value`` overrides narrow
them, e.g. to far targets), one search each, all in one batched env (N x pop simulations;
``np_throw.demos.search``); with ``--warm-pop`` all of them start from one far throw searched
first. Each minimizes the crossing error
|x_c - r_t| (5 m for a throw that never crosses its elevation or ends early; hops allowed),
plus the same end-effector speed penalty, and counts as a success as the env judges one.
Writes ``--out`` (a CSV that ``np_throw.evaluate --configs`` reads: the configuration
columns, then the search's best error, success, crossing and end-effector speed, then its
profile as ``seg<k>_j<j>``, segment k's normalized jerk of joint j) and prints
the share of configurations the search solved per distance band: a lower bound on what
the simulated robot can do with open-loop profiles of this length.

The best profile so far is kept in every generation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd
import torch
from torchrl.envs import TransformedEnv

from np_throw.cli import fail, run_main
from np_throw.demos import SPEED_LIMIT, SPEED_PENALTY, cem, timed_search
from np_throw.envs import make_env
from np_throw.envs.config import load_env_config
from np_throw.envs.scripted import BRAKE_STEPS, SEGMENT_STEPS, run_profile

UNCLEAN_PENALTY = 1.5  # m, for a throw that hops or leaves the tray downwards


def crossing_distance(env: TransformedEnv, segments: torch.Tensor,
                      args: argparse.Namespace) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """(score, {"x": crossing x}) of [N, S, J] profiles from one start; a throw that never
    crosses or ends early scores -1."""
    n = segments.shape[0]
    q0 = args.q0 if args.q0 is not None else env.base_env.cfg.robot.home
    out = run_profile(
        env, segments, segments.shape[1] * SEGMENT_STEPS + BRAKE_STEPS,
        q0=torch.tensor(q0, dtype=torch.float64), target=torch.tensor([3.0, args.target_z]),
        object=torch.tensor(args.object),
    )
    o = out["outcome"]
    miss = torch.full((n,), -1.0)
    x = torch.where(o["crossed"].squeeze(-1) > 0, o["cross_x"].squeeze(-1), miss)
    x = torch.where(out["ended_early"], miss, x)
    score = x - SPEED_PENALTY * (o["max_ee_speed"].squeeze(-1) - SPEED_LIMIT).clamp_min(0)
    if not args.allow_unclean:
        clean = (o["num_releases"].squeeze(-1) == 1) & (o["release_vel"][:, 1] > 0)
        score = torch.where(clean, score, score - UNCLEAN_PENALTY)
    return score, {"x": x}


def search_configs(args: argparse.Namespace) -> None:
    """Per-configuration mode: search each sampled configuration, write the CSV, print bands."""
    if args.out is None:
        fail("--configs needs --out (the CSV of configurations and results)")
    overrides = list(args.overrides) + ([] if args.timestep is None else [f"env.sim.timestep={args.timestep}"])
    cfg = load_env_config(args.config, overrides)
    table, seconds = timed_search(cfg, args.configs, args.pop, args.segments, args.iters, args.seed,
                                  args.warm_pop, args.warm_iters, args.warm_std)
    m = len(table)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(out, index=False)
    bands = pd.cut(table["r_t"], [0.0, 2.0, 2.5, 3.0, 3.5, float("inf")])
    print(table.groupby(bands, observed=True)["search_success"].agg(["mean", "size"]).rename(
        columns={"mean": "solved", "size": "configs"}).to_string())
    print(f"solved {table['search_success'].mean():.1%} of {m} configurations in {seconds:.0f} s; wrote {out}")


def main() -> None:
    """Run the search and print the best profile (or the per-configuration table)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iters", type=int, default=8)
    p.add_argument("--pop", type=int, default=256)
    p.add_argument("--segments", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--q0", type=float, nargs=3, default=None, help="planar start joints (default: home)")
    p.add_argument("--target-z", type=float, default=0.0, help="crossing elevation (m)")
    p.add_argument("--object", type=float, nargs=5, default=[0.5, 0.1, 0.1, 0.6, 0.6],
                   metavar=("MASS", "WIDTH", "HEIGHT", "MU_S", "MU_K"))
    p.add_argument("--allow-unclean", action="store_true", help="no penalty for hops or downward releases")
    p.add_argument("--timestep", type=float, default=None, help="physics step (default: the config's)")
    p.add_argument("--configs", type=int, default=None, help="per-configuration mode: this many sampled configs")
    p.add_argument("--config", default=None,
                   help="per-configuration mode: the env of this run config (e.g. cpu; default the paper's)")
    p.add_argument("--out", default=None, help="per-configuration mode: CSV to write")
    p.add_argument("--warm-pop", type=int, default=0,
                   help="per-configuration mode: start every search from one far throw searched with this population")
    p.add_argument("--warm-iters", type=int, default=12, help="... and this many generations")
    p.add_argument("--warm-std", type=float, default=0.3, help="... and this std around it")
    p.add_argument("overrides", nargs="*", help="env overrides (per-configuration mode), e.g. env.target.r=[2.5,3.5]")
    args = p.parse_args()
    for name in ("iters", "pop", "segments"):
        if getattr(args, name) < 1:
            fail(f"--{name} must be >= 1")
    if args.configs is not None:
        if args.configs < 1:
            fail("--configs must be >= 1")
        search_configs(args)
        return
    g = torch.Generator().manual_seed(args.seed)
    if args.overrides:
        fail("env overrides need --configs")
    env = make_env(num_envs=args.pop, normalize=False,
                   overrides=None if args.timestep is None else [f"env.sim.timestep={args.timestep}"])
    best, _, extra = cem(lambda s: crossing_distance(env, s, args), 1, args.pop, args.segments, args.iters, g,
                         label=lambda sc, ex: f"best score {float(sc[0]):.2f} (crossing {float(ex['x'][0]):.2f} m)")
    print("best crossing distance", round(float(extra["x"][0]), 3))
    print("THROW_SEGMENTS =", [[round(float(v), 2) for v in row] for row in best[0]])


if __name__ == "__main__":
    run_main(main)
