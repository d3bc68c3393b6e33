"""One deterministic throw of a checkpoint, step by step: ``python -m np_throw.tools.trace_throw``.

    python -m np_throw.tools.trace_throw --checkpoint checkpoints/cpu_seed2.pt --target 3.0 0.25

Prints, per 20 Hz policy step, the action, the commanded joint velocities, the tray pitch,
the tray's and the object's world velocity (x, z and speed), their positions, whether the
object is on the tray and the number of releases so far: raw simulator values, not the
normalized observations: what a throw does, e.g. whether the object slides off a tray that
flicks upwards or leaves it at the top of a swing.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from np_throw.checkpoint import SHIPPED_POLICY
from np_throw.cli import run_main
from np_throw.rollout import Policy


def main() -> None:
    """Run one throw and print its trace."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=SHIPPED_POLICY)
    ap.add_argument("--target", type=float, nargs=2, default=[3.0, 0.25], metavar=("R", "Z"))
    ap.add_argument("--object", type=float, nargs=5, default=[0.55, 0.125, 0.15, 0.6, 0.6],
                    metavar=("MASS", "WIDTH", "HEIGHT", "MU_S", "MU_K"))
    ap.add_argument("--q0", type=float, nargs=3, default=None, help="planar joints (default: the home pose)")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("overrides", nargs="*", help="e.g. env.sim.timestep=0.001")
    args = ap.parse_args()
    policy = Policy(args.checkpoint, args.overrides)
    env, actor = policy.make_env(1, 0)
    q0 = args.q0 if args.q0 is not None else policy.cfg.env.robot.home
    env.base_env.stage_reset(q0=torch.tensor(q0), target=torch.tensor(args.target), object=torch.tensor(args.object))
    sim = env.base_env.sim
    td = env.reset()
    fmt = np.array2string
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for k in range(args.steps):
            td = actor(td)
            action = td["action"][0].numpy()
            td = env.step(td)["next"]
            qd = td["integrator", "x"][0, 1].numpy()
            tv, tp = sim.sensor("tray_linvel")[0][[0, 2]], sim.sensor("tray_pos")[0][[0, 2]]
            ov, op = sim.obj_vel[0][:2], sim.obj_pos[0][:2]
            print(f"{k:2d} a {fmt(action, precision=2)} qd {fmt(qd, precision=2)} pitch {sim.arm_q[0].sum():+.2f} "
                  f"tray v {fmt(tv, precision=2)} {np.hypot(*tv):.2f} m/s  object v {fmt(ov, precision=2)} "
                  f"{np.hypot(*ov):.2f} m/s  tray {fmt(tp, precision=2)} object {fmt(op, precision=2)} "
                  f"on tray {int(sim.on_tray()[0])} releases {int(td['outcome', 'num_releases'][0, 0])}")
            if td["done"].item():
                print(f"episode over after {k + 1} steps: success {bool(td['outcome', 'success'].item())}, "
                      f"crossing x {td['outcome', 'cross_x'].item():.2f} m")
                break


if __name__ == "__main__":
    run_main(main)
