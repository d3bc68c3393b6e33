"""Behaviour-clone searched open-loop throws into a trained policy:
``python -m np_throw.tools.clone_throws --checkpoint CK --demos F.csv --out CLONED.pt``.

``--demos`` is a CSV from ``np_throw.tools.find_throw --configs N --out F.csv`` (configurations,
the search's success and its best profile ``seg<k>_j<j>``). The profiles that succeeded are
rolled open loop through the checkpoint's env stack (observation normalization frozen at its
statistics), recording what the policy would observe at each step and the action taken
(the profile's normalized jerk, then the braking law). The actor's deterministic action
(``tanh(loc)`` for a tanh_normal policy, the mean ``loc`` itself for a normal one, whose
clipping would stop the gradient) is then fitted to those actions (mean squared error over the
steps up to the end of each episode), while a second term keeps it at the checkpoint's own actions on
``--keep-envs`` fresh episodes of the training distribution (weight ``--keep``), so that what it
already throws is not forgotten. Writes a checkpoint in the same format (critic, optimizer and
normalization unchanged) that ``np_throw.evaluate`` and ``np_throw.train --resume`` take, and
prints the fit before and after.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from np_throw.cli import fail, run_main
from np_throw.demos import read_demos, record
from np_throw.envs import POLICY_KEYS
from np_throw.modules import mean_action
from np_throw.rollout import Policy


def record_demos(pol: Policy, table: pd.DataFrame, seed: int) -> tuple[TensorDictBase, torch.Tensor]:
    """(observations [K, D] as the actor reads them, actions [K, J]) of the demos' live steps."""
    env, _ = pol.make_env(len(table), seed)
    steps = record(env, table, list(POLICY_KEYS))
    return steps.select(*POLICY_KEYS), steps["action"]


def record_own(pol: Policy, n: int, steps: int, seed: int):
    """(the checkpoint's actor, the observations it meets on ``n`` fresh training-distribution
    episodes)."""
    env, actor = pol.make_env(n, seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(steps, actor, break_when_any_done=False)
    return actor, td.reshape(-1).select(*POLICY_KEYS)


def main() -> None:
    """Fit, report and write the cloned checkpoint."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--demos", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=300, help="full-batch Adam steps")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--keep", type=float, default=1.0, help="weight of staying at the checkpoint's own actions")
    ap.add_argument("--keep-envs", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.epochs < 1 or args.lr <= 0 or args.keep < 0 or args.keep_envs < 1:
        fail("--epochs and --keep-envs must be >= 1, --lr > 0, --keep >= 0")
    try:
        table = read_demos(args.demos)
    except ValueError as err:
        fail(str(err))
    table = table[table["search_success"].astype(bool)].reset_index(drop=True)
    if table.empty:
        fail(f"{args.demos}: no successful demonstration to clone")
    pol = Policy(args.checkpoint, at_eval_timestep=False)  # the demonstrations' and the training's physics
    obs, act = record_demos(pol, table, args.seed)
    actor, own = record_own(pol, args.keep_envs, pol.cfg.env.task.horizon, args.seed + 1)
    head = actor.module[0].module

    def action(td) -> torch.Tensor:
        return mean_action(actor, td, pol.cfg.train.action_dist)

    with torch.no_grad():
        own_target = action(own)

    def losses() -> tuple[torch.Tensor, torch.Tensor]:
        return (action(obs) - act).square().mean(), (action(own) - own_target).square().mean()

    params = list(head.body.parameters())
    opt = torch.optim.Adam(params, lr=args.lr)
    with torch.no_grad():
        fit0, _ = losses()
    print(f"{len(table)} demonstrations, {len(act)} steps; {len(own_target)} own steps kept; "
          f"demo action error before {float(fit0):.4f}", flush=True)
    for epoch in range(args.epochs):
        fit, keep = losses()
        opt.zero_grad(set_to_none=True)
        (fit + args.keep * keep).backward()
        opt.step()
        if epoch % max(1, args.epochs // 10) == 0 or epoch == args.epochs - 1:
            print(f"epoch {epoch:4d}: demo action error {float(fit):.4f}, own action drift {float(keep):.4f}",
                  flush=True)
    ck = dict(pol.ck)
    ck["actor"] = actor.state_dict()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ck, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    run_main(main)
