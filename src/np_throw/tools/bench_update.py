"""The PPO update in float32 against bfloat16 inner layers: ``python -m np_throw.tools.bench_update``.

Also prints what ``train.matmul_dtype: auto`` picks on this machine (``np_throw.numerics``) beside
the faster of the two measured updates, so that a user can see the pick is right.

Collects one batch of a config (``--checkpoint`` to collect with a trained policy, whose
action distribution is sharper and so more sensitive to rounding), then on that batch:

- precision: the log-probability of the batch's actions and the state values under the same
  weights with ``train.matmul_dtype`` float32 and bfloat16 (mean |difference|, and
  ``0.5 E[d^2]``, the KL-like figure to set against ``train.kl_target``);
- speed: ``Trainer.update`` (GAE, epochs of minibatch PPO, Adam) and one actor forward on
  ``num_envs`` observations (the collector's per-step inference), alternating the two
  precisions ``--repeats`` times; medians and their ratio (measured in this one run).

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
from np_throw.numerics import PROBE_ROWS, resolve
from np_throw.train import Trainer
from np_throw.train_config import load_config

DTYPES = ("float32", "bfloat16")


def timed(fn) -> float:
    """Seconds one call of ``fn`` takes."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    """Measure precision and speed of the two matmul dtypes and print them."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/cpu.yaml")
    ap.add_argument("--checkpoint", default=None, help="collect with this trained policy (a train checkpoint)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    if args.repeats < 1:
        fail("--repeats must be >= 1")
    trainers: dict[str, Trainer] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for dt in DTYPES:
            cfg = load_config(args.config, [*args.overrides, f"train.matmul_dtype={dt}"])
            trainers[dt] = Trainer(cfg, Path(tmp) / dt)
            if args.checkpoint:
                trainers[dt].load(Path(args.checkpoint))
        ref = trainers["float32"]
        trainers["bfloat16"].actor.load_state_dict(ref.actor.state_dict())
        trainers["bfloat16"].critic.load_state_dict(ref.critic.state_dict())
        t = ref.cfg.train
        fpb = t.num_envs * t.horizon
        collector = ref.collector(fpb)
        batch = next(iter(collector)).reshape(t.num_envs, -1)
        collector.shutdown()

        flat = batch.reshape(-1)
        logp, value = {}, {}
        with torch.no_grad():
            for dt, tr in trainers.items():
                dist = tr.actor.get_dist(flat.select(*tr.actor.in_keys).clone())
                logp[dt] = dist.log_prob(flat["action"]).float()
                value[dt] = tr.critic(flat.select(*tr.critic.in_keys).clone())["state_value"].float()
        d = logp["bfloat16"] - logp["float32"]
        precision = {
            "logp_abs_diff_mean": float(d.abs().mean()), "logp_abs_diff_p99": float(d.abs().quantile(0.99)),
            "kl_like": float(0.5 * (d ** 2).mean()), "kl_target": t.kl_target,
            "value_abs_diff_rel": float((value["bfloat16"] - value["float32"]).abs().mean()
                                        / value["float32"].abs().mean().clamp_min(1e-9)),
        }
        print(f"precision: |d logp| mean {precision['logp_abs_diff_mean']:.4f}, p99 "
              f"{precision['logp_abs_diff_p99']:.4f}; 0.5 E[d^2] = {precision['kl_like']:.2e} "
              f"(kl_target {t.kl_target}); values differ by {100 * precision['value_abs_diff_rel']:.2f} %",
              flush=True)

        obs = batch[:, 0].select(*ref.actor.in_keys)
        times: dict[str, dict[str, list[float]]] = {dt: {"update": [], "inference": []} for dt in DTYPES}
        for _ in range(args.repeats):
            for dt, tr in trainers.items():
                times[dt]["update"].append(timed(lambda tr=tr: tr.update(batch.clone())))
                with torch.no_grad():
                    times[dt]["inference"].append(timed(lambda tr=tr: [tr.actor(obs.clone()) for _ in range(10)]) / 10)
                print(f"{dt:9s} update {times[dt]['update'][-1]:6.2f} s ({fpb / times[dt]['update'][-1]:7.0f} frames/s)"
                      f"  inference {1000 * times[dt]['inference'][-1]:6.2f} ms", flush=True)
    med = {dt: {k: statistics.median(v) for k, v in times[dt].items()} for dt in DTYPES}
    result = {
        "config": args.config, "frames_per_batch": fpb, "actor_hidden": t.actor_hidden,
        "update_s": {dt: med[dt]["update"] for dt in DTYPES},
        "update_frames_per_s": {dt: fpb / med[dt]["update"] for dt in DTYPES},
        "inference_ms": {dt: 1000 * med[dt]["inference"] for dt in DTYPES},
        "update_speedup": med["float32"]["update"] / med["bfloat16"]["update"],
        "inference_speedup": med["float32"]["inference"] / med["bfloat16"]["inference"],
        **precision,
    }
    pick = resolve("auto", t.actor_hidden, min(t.minibatch_size, PROBE_ROWS))
    result.update(auto_pick=pick.chosen, probe_s=pick.seconds, cpu=pick.cpu, cpu_features=pick.features,
                  faster_update=min(DTYPES, key=lambda dt: med[dt]["update"]))
    print(f"bfloat16 inner layers: update {result['update_speedup']:.2f}x, inference "
          f"{result['inference_speedup']:.2f}x faster than float32")
    print(f"{pick.line()}; the faster update here: {result['faster_update']}")
    print(json.dumps(result))


if __name__ == "__main__":
    run_main(main)
