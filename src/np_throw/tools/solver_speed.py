"""Env steps per second of one config under MuJoCo solver settings, measured alternately in one
process (so that the machine's drift hits them alike), as ratios to the config's own settings.

    python -m np_throw.tools.solver_speed [--config cpu] [--num-envs 512] [--steps 24] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import torch

from np_throw.cli import run_main
from np_throw.envs import make_env

SETTINGS = {  # name -> env overrides
    "as configured": [],
    "pyramidal cone": ["env.sim.cone=pyramidal"],
    "newton, 10 iterations, tolerance 1e-6": ["env.sim.iterations=10", "env.sim.tolerance=1e-6"],
    "pgs, 10 iterations, pyramidal": ["env.sim.solver=pgs", "env.sim.iterations=10", "env.sim.cone=pyramidal"],
    "cg, 10 iterations, pyramidal": ["env.sim.solver=cg", "env.sim.iterations=10", "env.sim.cone=pyramidal"],
}


def main(argv: list[str] | None = None) -> None:
    """Print the best of ``--repeats`` rates per setting and its ratio to the configured one."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="cpu")
    p.add_argument("--num-envs", type=int, default=512)
    p.add_argument("--steps", type=int, default=24)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    n = args.num_envs
    envs = {k: make_env(args.config, num_envs=n, seed=0, overrides=v) for k, v in SETTINGS.items()}
    rates: dict[str, list[float]] = {k: [] for k in SETTINGS}
    gen = torch.Generator().manual_seed(0)
    for _ in range(args.repeats):
        for k, env in envs.items():
            td = env.reset()
            t0 = time.perf_counter()
            for _ in range(args.steps):
                td["action"] = 2 * torch.rand(n, 3, generator=gen) - 1
                td = env.step_and_maybe_reset(td)[1]
            rates[k].append(n * args.steps / (time.perf_counter() - t0))
    base = max(rates["as configured"])
    for k, v in rates.items():
        print(f"{k:40s} {max(v):8.0f} env steps/s  ({max(v) / base:.2f}x)")


if __name__ == "__main__":
    run_main(main)
