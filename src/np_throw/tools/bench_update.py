"""What the PPO update costs on this machine, two ways of running it side by side:
``python -m np_throw.tools.bench_update [--compare dtype|compile]``.

``--compare dtype`` (the default): float32 against bfloat16 inner layers; also prints what
``train.matmul_dtype: auto`` picks on this machine (``np_throw.numerics``) beside the faster of
the two measured updates, so that a user can see the pick is right. ``--compare compile``: the
float32 networks eager against ``torch.compile`` of their MLPs (the first update compiles;
its time is printed apart and not in the medians).

Collects one batch of a config (``--checkpoint`` to collect with a trained policy, whose
action distribution is sharper and so more sensitive to rounding), then on that batch:

- precision: the log-probability of the batch's actions and the state values under the same
  weights both ways (mean |difference|, and ``0.5 E[d^2]``, the KL-like figure to set against
  ``train.kl_target``);
- speed: ``Trainer.update`` (GAE, epochs of minibatch PPO, Adam) and one actor forward on
  ``num_envs`` observations (the collector's per-step inference), alternating the two
  ``--repeats`` times; medians and their ratio (measured in this one run).

JSON on the last line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import torch

from np_throw.cli import fail, run_main
from np_throw.modules import ConcatMLP
from np_throw.numerics import PROBE_ROWS, resolve
from np_throw.train import Trainer
from np_throw.train_config import load_config

COMPARISONS = {  # --compare: the two variants, each as its train.matmul_dtype and whether its MLPs are compiled
    "dtype": {"float32": ("float32", False), "bfloat16": ("bfloat16", False)},
    "compile": {"eager": ("float32", False), "compiled": ("float32", True)},
}


def timed(fn) -> float:
    """Seconds one call of ``fn`` takes."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def compile_mlps(tr: Trainer) -> None:
    """Compile every ConcatMLP's MLP of the actor and the critic in place (``nn.Module.compile``:
    the module tree, which the loss module's functional parameters follow, stays as it is)."""
    for net in (tr.actor, tr.critic):
        for m in net.modules():
            if isinstance(m, ConcatMLP):
                m.mlp.compile()


def main() -> None:
    """Measure precision and speed of the two variants and print them."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/cpu.yaml")
    ap.add_argument("--checkpoint", default=None, help="collect with this trained policy (a train checkpoint)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--compare", choices=list(COMPARISONS), default="dtype",
                    help="float32 against bfloat16 inner layers, or eager against torch.compile")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    if args.repeats < 1:
        fail("--repeats must be >= 1")
    variants = COMPARISONS[args.compare]
    names = list(variants)
    trainers: dict[str, Trainer] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (dt, _) in variants.items():
            cfg = load_config(args.config, [*args.overrides, f"train.matmul_dtype={dt}"])
            trainers[name] = Trainer(cfg, Path(tmp) / name)
            if args.checkpoint:
                trainers[name].load(Path(args.checkpoint))
        ref, other = trainers[names[0]], trainers[names[1]]
        other.actor.load_state_dict(ref.actor.state_dict())
        other.critic.load_state_dict(ref.critic.state_dict())
        for name, (_, compiled) in variants.items():
            if compiled:
                compile_mlps(trainers[name])
        t = ref.cfg.train
        fpb = t.num_envs * t.horizon
        collector = ref.collector(fpb)
        batch = next(iter(collector)).reshape(t.num_envs, -1)
        collector.shutdown()

        flat = batch.reshape(-1)
        logp, value = {}, {}
        with torch.no_grad():
            for name, tr in trainers.items():
                dist = tr.actor.get_dist(flat.select(*tr.actor.in_keys).clone())
                logp[name] = dist.log_prob(flat["action"]).float()
                value[name] = tr.critic(flat.select(*tr.critic.in_keys).clone())["state_value"].float()
        d = logp[names[1]] - logp[names[0]]
        precision = {
            "logp_abs_diff_mean": float(d.abs().mean()), "logp_abs_diff_p99": float(d.abs().quantile(0.99)),
            "kl_like": float(0.5 * (d ** 2).mean()), "kl_target": t.kl_target,
            "value_abs_diff_rel": float((value[names[1]] - value[names[0]]).abs().mean()
                                        / value[names[0]].abs().mean().clamp_min(1e-9)),
        }
        print(f"precision: |d logp| mean {precision['logp_abs_diff_mean']:.4f}, p99 "
              f"{precision['logp_abs_diff_p99']:.4f}; 0.5 E[d^2] = {precision['kl_like']:.2e} "
              f"(kl_target {t.kl_target}); values differ by {100 * precision['value_abs_diff_rel']:.2f} %",
              flush=True)

        obs = batch[:, 0].select(*ref.actor.in_keys)
        first = {}
        if args.compare == "compile":  # the first update and inference compile: timed apart
            for name, tr in trainers.items():
                first[name] = timed(lambda tr=tr: tr.update(batch.clone()))
                with torch.no_grad():
                    tr.actor(obs.clone())
                print(f"{name:9s} first update {first[name]:6.2f} s (compiles)", flush=True)
        times: dict[str, dict[str, list[float]]] = {n: {"update": [], "inference": []} for n in names}
        for _ in range(args.repeats):
            for name, tr in trainers.items():
                tn = times[name]
                tn["update"].append(timed(lambda tr=tr: tr.update(batch.clone())))
                with torch.no_grad():
                    tn["inference"].append(timed(lambda tr=tr: [tr.actor(obs.clone()) for _ in range(10)]) / 10)
                print(f"{name:9s} update {tn['update'][-1]:6.2f} s ({fpb / tn['update'][-1]:7.0f} frames/s)"
                      f"  inference {1000 * tn['inference'][-1]:6.2f} ms", flush=True)
    med = {n: {k: statistics.median(v) for k, v in times[n].items()} for n in names}
    a, b = names
    result = {
        "config": args.config, "compare": args.compare, "frames_per_batch": fpb, "actor_hidden": t.actor_hidden,
        "update_s": {n: med[n]["update"] for n in names},
        "update_frames_per_s": {n: fpb / med[n]["update"] for n in names},
        "inference_ms": {n: 1000 * med[n]["inference"] for n in names},
        "update_speedup": med[a]["update"] / med[b]["update"],  # of the second over the first
        "inference_speedup": med[a]["inference"] / med[b]["inference"],
        "faster_update": min(names, key=lambda n: med[n]["update"]),
        **precision,
    }
    print(f"{b}: update {result['update_speedup']:.2f}x, inference {result['inference_speedup']:.2f}x "
          f"as fast as {a}")
    if first:
        result["first_update_s"] = first
    if args.compare == "dtype":
        pick = resolve("auto", t.actor_hidden, min(t.minibatch_size, PROBE_ROWS))
        result.update(auto_pick=pick.chosen, probe_s=pick.seconds, cpu=pick.cpu, cpu_features=pick.features)
        print(f"{pick.line()}; the faster update here: {result['faster_update']}")
    print(json.dumps(result))


if __name__ == "__main__":
    run_main(main)
