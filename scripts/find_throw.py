"""Cross-entropy search for an open-loop throwing profile (see np_throw.envs.scripted).

    python scripts/find_throw.py --iters 8 --pop 256
    python scripts/find_throw.py --segments 8 --pop 512 --iters 12 --q0 0 1.571 -1.571 --target-z 0.25

Maximizes how far a box (default 10 cm, 0.5 kg, mu 0.6) thrown from ``--q0`` (default the
home pose) crosses the elevation ``--target-z``, minus 1.5 m for a throw that is not clean
(more than one release, or released downwards; ``--allow-unclean`` drops this) and 2 m per
m/s of end-effector speed above 5 m/s. The best profile so far is kept in every
generation. The first form found ``THROW_SEGMENTS``; the second is the reach check of
docs/training.md (how far the simulated robot can throw at all from a given start).
"""

from __future__ import annotations

import argparse

import torch
from torchrl.envs import TransformedEnv

from np_throw.envs import make_env
from np_throw.envs.scripted import SEGMENT_STEPS, run_profile

UNCLEAN_PENALTY = 1.5  # m, for a throw that hops or leaves the tray downwards
SPEED_LIMIT = 5.0  # m/s, end-effector speed above which a throw is penalized
SPEED_PENALTY = 2.0  # m per m/s above SPEED_LIMIT


def crossing_distance(env: TransformedEnv, segments: torch.Tensor,
                      args: argparse.Namespace) -> tuple[torch.Tensor, torch.Tensor]:
    """(score, crossing x) of [N, S, J] profiles; a throw that never crosses or ends early scores -1."""
    n = segments.shape[0]
    q0 = args.q0 if args.q0 is not None else env.base_env.cfg.robot.home
    out = run_profile(
        env, segments, segments.shape[1] * SEGMENT_STEPS + 24,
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
    return score, x


def main() -> None:
    """Run the search and print the best profile."""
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
    args = p.parse_args()
    env = make_env(num_envs=args.pop, normalize=False,
                   overrides=None if args.timestep is None else [f"sim.timestep={args.timestep}"])
    g = torch.Generator().manual_seed(args.seed)
    mean = torch.zeros(args.segments, 3)
    std = torch.full((args.segments, 3), 0.7)
    n_elite = args.pop // 8
    best, best_score, best_x = None, -float("inf"), -1.0
    for it in range(args.iters):
        pop = (mean + std * torch.randn(args.pop, args.segments, 3, generator=g)).clamp(-1, 1)
        if best is not None:
            pop[0] = best
        score, x = crossing_distance(env, pop, args)
        elite = score.topk(n_elite)
        mean, std = pop[elite.indices].mean(0), pop[elite.indices].std(0) + 0.05
        i = int(score.argmax())
        if float(score[i]) > best_score:
            best_score, best_x, best = float(score[i]), float(x[i]), pop[i].clone()
        print(f"iter {it}: best score {best_score:.2f} (crossing {best_x:.2f} m), elite mean {elite.values.mean():.2f}")
    print("best crossing distance", round(best_x, 3))
    print("THROW_SEGMENTS =", [[round(float(v), 2) for v in row] for row in best])


if __name__ == "__main__":
    main()
