"""Where one PPO iteration's time goes on this machine: ``python -m np_throw.tools.profile_train``.

Runs ``--iterations`` iterations of a config under cProfile and prints seconds and shares for
physics (``mujoco.batch`` rollouts), ThrowEnv's Python around them, the transforms and TorchRL
env plumbing (JerkIntegrator, VecNorm, step counting), the PPO update (GAE, losses, backward,
Adam) and the rest (policy inference in the collector, logging). JSON on the last line.
The periodic evaluation (``train.eval_every``) is switched off: it steps its own env outside the
collector, once every so many iterations, and would be counted as an iteration's physics.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import tempfile
import time
from pathlib import Path

from np_throw.cli import run_main
from np_throw.train import Trainer
from np_throw.train_config import load_config


def cumulative(stats: pstats.Stats, file_part: str, func: str) -> float:
    """Cumulative seconds of functions named ``func`` in files containing ``file_part``."""
    total = 0.0
    for (path, _, name), (_, _, _, ct, _) in stats.stats.items():
        if name == func and file_part in path:
            total += ct
    return total


def main() -> None:
    """Profile a short training run and print the breakdown."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--config", default="configs/cpu.yaml")
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    probe = load_config(args.config, args.overrides)
    frames = probe.train.num_envs * probe.train.horizon * args.iterations
    cfg = load_config(args.config, [*args.overrides, f"train.total_frames={frames}", "train.eval_every=0"])
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, Path(tmp))
        prof = cProfile.Profile()
        t0 = time.perf_counter()
        prof.enable()
        trainer.run()
        prof.disable()
        wall = time.perf_counter() - t0
    st = pstats.Stats(prof)
    physics = cumulative(st, "mujoco", "rollout")
    env_step = cumulative(st, "throw_env.py", "_step")
    rollout_env = cumulative(st, "torchrl/envs/common.py", "step_and_maybe_reset")
    update = cumulative(st, "np_throw/train.py", "update")
    parts = {
        "wall_s": wall, "frames": frames, "frames_per_s": frames / wall,
        "physics_s": physics,  # mujoco.batch rollouts
        "throw_env_python_s": max(env_step - physics, 0.0),  # ThrowEnv._step around the physics
        "transforms_and_torchrl_s": max(rollout_env - env_step, 0.0),  # JerkIntegrator, VecNorm, ...
        "ppo_update_s": update,  # GAE, losses, backward, Adam
        "policy_and_rest_s": max(wall - rollout_env - update, 0.0),  # actor in the collector, logging
    }
    print(f"{frames} frames in {wall:.1f} s ({frames / wall:.0f} frames/s); cProfile adds overhead to "
          "Python-heavy parts")
    for key in ("physics_s", "throw_env_python_s", "transforms_and_torchrl_s", "ppo_update_s", "policy_and_rest_s"):
        print(f"  {key:24s} {parts[key]:7.1f} s  {100 * parts[key] / wall:5.1f} %")
    print(json.dumps(parts))


if __name__ == "__main__":
    run_main(main)
