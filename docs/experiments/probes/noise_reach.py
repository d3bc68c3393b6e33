"""How far does random exploration throw? Open-loop tanh-Gaussian jerk noise from one start.

    python scripts/noise_reach.py --num 1024 --holds 1 3 6 --sigmas 1.0 0.5

Rolls ``--num`` episodes from the home pose (or ``--q0``) with normalized jerk
``tanh(N(0, sigma))`` per joint, drawn afresh every ``hold`` policy steps (1: independent per
step, as a PPO policy's noise at mean 0), for ``--steps`` steps, then the braking law of
``np_throw.envs.scripted``; prints the distribution of the crossing point at ``--target-z``.
It tells whether far throws lie within reach of undirected exploration (docs/training.md).
"""

from __future__ import annotations

import argparse

import torch
from torchrl.envs import TransformedEnv

from np_throw.envs import make_env
from np_throw.envs.scripted import run_profile


def crossing_points(env: TransformedEnv, noise: torch.Tensor, hold: int, extra: int,
                    init: dict) -> torch.Tensor:
    """Crossing x per episode (-1 where the object never crossed) for noise [N, K, J], each
    draw held for ``hold`` policy steps, then ``extra`` steps of braking."""
    out = run_profile(env, torch.tanh(noise), noise.shape[1] * hold + extra, segment_steps=hold, **init)
    crossed, x = out["outcome", "crossed"].squeeze(-1) > 0, out["outcome", "cross_x"].squeeze(-1)
    return torch.where(crossed, x, torch.full_like(x, -1.0))


def main() -> None:
    """Print crossing-point percentiles for each (hold, sigma)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num", type=int, default=1024)
    p.add_argument("--steps", type=int, default=42, help="noisy policy steps before braking (up to whole holds)")
    p.add_argument("--holds", type=int, nargs="+", default=[1, 3, 6])
    p.add_argument("--sigmas", type=float, nargs="+", default=[1.0, 0.5])
    p.add_argument("--q0", type=float, nargs=3, default=None, help="planar start joints (default: home)")
    p.add_argument("--target-z", type=float, default=0.25)
    p.add_argument("--object", type=float, nargs=5, default=[0.55, 0.125, 0.15, 0.6, 0.6],
                   metavar=("MASS", "WIDTH", "HEIGHT", "MU_S", "MU_K"))
    p.add_argument("--timestep", type=float, default=0.002)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    env = make_env(num_envs=args.num, normalize=False, overrides=[f"env.sim.timestep={args.timestep}"])
    q0 = args.q0 if args.q0 is not None else env.base_env.cfg.robot.home
    init = {"q0": torch.tensor(q0, dtype=torch.float64), "target": torch.tensor([3.0, args.target_z]),
            "object": torch.tensor(args.object)}
    for hold in args.holds:
        for sigma in args.sigmas:
            g = torch.Generator().manual_seed(args.seed)
            noise = sigma * torch.randn(args.num, args.steps // hold + 1, 3, generator=g)
            x = crossing_points(env, noise[:, : -(-args.steps // hold)], hold, 22, init)
            q = torch.quantile(x, torch.tensor([0.5, 0.9, 0.99])).tolist()
            print(f"hold {hold}, sigma {sigma}: crossed {float((x > 0).float().mean()):.0%}, crossing x median "
                  f"{q[0]:.2f} / p90 {q[1]:.2f} / p99 {q[2]:.2f} / max {float(x.max()):.2f} m, "
                  f"beyond 2.5 m: {int((x > 2.5).sum())}, beyond 3 m: {int((x > 3).sum())}", flush=True)


if __name__ == "__main__":
    main()
