"""Where one PPO update's KL comes from: saturated against unsaturated actions.

Loads a run's checkpoint into a Trainer (the run's own config), collects one batch, and reports

- the KL estimate before any update, with the collector's log-probabilities and rescored ones
  (``Trainer.rescore``), and how far the two scorings lie apart on saturated actions;
- after one ``Trainer.update`` (GAE, the configured epochs, the adaptive lr), the per-sample
  log-ratio between the old and the new policy, split by whether an action component is
  saturated (|a| > ``--saturated``), with ``train.rescore_actions`` as the run had it or as given.

::

    python -m np_throw.tools.kl_sources runs/NAME runs/NAME/snapshots/iter_0480.pt train.rescore_actions=true
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch

from np_throw.cli import run_main
from np_throw.train import Trainer
from np_throw.train_config import load_config


def main(argv: list[str] | None = None) -> None:
    """Parse the command line and print the KL's sources."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path, help="the run whose config.yaml builds the Trainer")
    p.add_argument("checkpoint", type=Path, help="a latest.pt / snapshot of that run")
    p.add_argument("--saturated", type=float, default=0.999, help="|a| above this counts as saturated")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("overrides", nargs="*", help="section.key=value on top of the run's config")
    args = p.parse_args(argv)
    cfg = load_config(args.run_dir / "config.yaml", args.overrides)
    cfg.train.eval_every = 0
    cfg.train.seed = args.seed
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, Path(tmp))
        trainer.load(args.checkpoint)
        t = cfg.train
        collector = trainer.collector(t.num_envs * t.horizon)
        batch = next(iter(collector)).reshape(t.num_envs, -1)
        collector.shutdown()
        key = trainer.loss.tensor_keys.sample_log_prob
        flat = batch.reshape(-1)
        comp = flat["action"].abs() > args.saturated  # per action component
        sat = comp.any(-1)  # per sample
        with torch.no_grad():
            trainer.gae(batch)  # the loss's critic term needs the value targets
            collected = batch.get(key).reshape(-1).clone()
            kl_collected = float(trainer.loss(batch.reshape(-1))["kl_approx"])
            trainer.rescore(batch)
            rescored = batch.get(key).reshape(-1).clone()
            kl_rescored = float(trainer.loss(batch.reshape(-1))["kl_approx"])
            batch.set_(key, collected.reshape(batch.shape))
        gap = (collected - rescored)[sat]
        share = float(sat.float().mean()) * 100
        print(f"{args.checkpoint.parent.name}/{args.checkpoint.name}: lr {trainer.lr:.2e}, {share:.1f} % of actions"
              f" saturated (|a| > {args.saturated})")
        print(f"before any update: KL {kl_collected:.4f} (collector's log-probs), {kl_rescored:.4f} (rescored);"
              + (f" collector minus rescored on saturated actions: {float(gap.mean()):.3g} nats" if len(gap) else ""))
        with torch.no_grad():  # how far past the saturation the means (pre-tanh for tanh_normal) sit
            loc = trainer.actor.module[0](flat.select(*trainer.actor.in_keys).clone())["loc"].abs()
        if comp.any():
            print(f"Gaussian mean |loc| of the saturated components: median {float(loc[comp].median()):.2f},"
                  f" 99th percentile {float(loc[comp].float().quantile(0.99)):.2f}, max {float(loc[comp].max()):.2f}")
        old = rescored if t.rescore_actions else collected
        losses = trainer.update(batch)
        with torch.no_grad():
            ratio = old - trainer.score(batch).reshape(-1)
        print(f"after one update (rescore_actions={t.rescore_actions}, {t.epochs} epochs): "
              f"logged KL {losses['kl']:.4f}, lr now {trainer.lr:.2e}")
        for name, m in (("saturated", sat), ("unsaturated", ~sat)):
            r = ratio[m]
            if not len(r):
                print(f"  {name:11s}: none")
                continue
            print(f"  {name:11s}: mean log-ratio old/new {float(r.mean()):+.4f}, "
                  f"|log-ratio| > 1 for {int((r.abs() > 1).sum())} of {int(m.sum())}, max {float(r.abs().max()):.2f}")


if __name__ == "__main__":
    run_main(main)
