"""Cross-entropy search for an open-loop throwing profile (see np_throw.envs.scripted).

    python scripts/find_throw.py --iters 8 --pop 256

Maximizes the landing distance of a 10 cm, 0.5 kg box thrown from the home pose, minus
1.5 m for a throw that is not clean (more than one release, or released downwards) and
2 m per m/s of end-effector speed above 5 m/s.
"""

from __future__ import annotations

import argparse

import torch

from np_throw.envs import make_env
from np_throw.envs.scripted import SEGMENT_STEPS, run_profile

UNCLEAN_PENALTY = 1.5  # m, for a throw that hops or leaves the tray downwards


def landing_distance(segments: torch.Tensor, steps: int = 40) -> tuple[torch.Tensor, torch.Tensor]:
    """Landing point and early-termination flag for [N, S, J] profiles."""
    n = segments.shape[0]
    env = make_env(num_envs=n, normalize=False)
    out = run_profile(
        env, segments, steps,
        q0=torch.tensor(env.base_env.cfg.robot.home, dtype=torch.float64),
        target=torch.tensor([3.0, 0.0]),
        object=torch.tensor([0.5, 0.1, 0.1, 0.6, 0.6]),
    )
    o = out["outcome"]
    x = torch.where(o["crossed"].squeeze(-1) > 0, o["cross_x"].squeeze(-1), torch.full((n,), -1.0))
    clean = (o["num_releases"].squeeze(-1) == 1) & (o["release_vel"][:, 1] > 0)
    # a clean throw leaves the tray once, upwards, below the 5 m/s end-effector limit
    x = torch.where(clean, x, x - UNCLEAN_PENALTY) - 2.0 * (o["max_ee_speed"].squeeze(-1) - 5.0).clamp_min(0)
    return x, out["ended_early"]


def main() -> None:
    """Run the search and print the best profile."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--iters", type=int, default=8)
    p.add_argument("--pop", type=int, default=256)
    p.add_argument("--segments", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    g = torch.Generator().manual_seed(args.seed)
    mean = torch.zeros(args.segments, 3)
    std = torch.full((args.segments, 3), 0.7)
    best, best_x = None, -1.0
    for it in range(args.iters):
        pop = (mean + std * torch.randn(args.pop, args.segments, 3, generator=g)).clamp(-1, 1)
        x, hit = landing_distance(pop, steps=args.segments * SEGMENT_STEPS + 24)
        x = torch.where(hit, torch.full_like(x, -1.0), x)
        elite = pop[x.topk(args.pop // 8).indices]
        mean, std = elite.mean(0), elite.std(0) + 0.05
        i = int(x.argmax())
        if float(x[i]) > best_x:
            best_x, best = float(x[i]), pop[i].clone()
        print(f"iter {it}: best {x.max():.2f} m, elite mean {x.topk(args.pop // 8).values.mean():.2f} m")
    print("best landing distance", round(best_x, 3))
    print("THROW_SEGMENTS =", [[round(float(v), 2) for v in row] for row in best])


if __name__ == "__main__":
    main()
