"""Evaluate a policy: ``python -m np_throw.evaluate --checkpoint PATH --num-configs 4096 --seed S --out DIR``.

The deterministic policy (the TanhNormal's deterministic action) runs one 64-step episode on
each of ``--num-configs`` fresh configurations from the Table I ranges of the checkpoint's
config (``env.*`` overrides change them), or on the rows of ``--configs CSV`` (columns
q1 q2 q3 r_t z_t mass width height mu_s mu_k, and optionally the observed *_obs fields).
The observation normalization is frozen at its trained statistics. Writes
``DIR/summary.json`` and ``DIR/episodes.csv`` (one row per configuration: its parameters
and outcome) and prints a short summary.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import pandas as pd
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from np_throw.config import Config, EnvConfig, apply_overrides, from_dict
from np_throw.envs import make_env, vecnorm_of
from np_throw.envs.sampling import OBJECT_FIELDS
from np_throw.modules import make_actor

CONFIG_COLUMNS = ["q1", "q2", "q3", "r_t", "z_t", *OBJECT_FIELDS]
OBS_COLUMNS = [f"{f}_obs" for f in OBJECT_FIELDS]


class Policy:
    """A trained actor with its env settings and frozen normalization statistics."""

    def __init__(self, checkpoint: str | Path, overrides: list[str] | None = None):
        path = Path(checkpoint)
        if not path.is_file():
            raise FileNotFoundError(f"checkpoint not found: {path}")
        self.ck = torch.load(path, map_location="cpu", weights_only=False)
        if "actor" not in self.ck or "config" not in self.ck:
            raise ValueError(f"{path}: not an np_throw checkpoint (no actor/config)")
        data = apply_overrides(dict(self.ck["config"]), list(overrides or []))
        self.cfg: Config = from_dict(Config, data).validate()
        self.path = path

    def make_env(self, num_envs: int, seed: int) -> Any:
        """The trained env stack with frozen statistics, and the actor on it."""
        env = frozen_env(self.cfg.env, num_envs, seed, self.ck.get("vecnorm"))
        t = self.cfg.train
        actor = make_actor(env, t.actor_hidden, t.init_log_std, matmul_dtype=t.matmul_dtype)
        actor.load_state_dict(self.ck["actor"])
        actor.eval()
        return env, actor


def frozen_env(cfg: EnvConfig, num_envs: int, seed: int, vecnorm: dict[str, Any] | None) -> Any:
    """A ``make_env`` stack whose observation normalization holds ``vecnorm`` (a VecNormV2
    state dict, e.g. a checkpoint's) and is frozen there."""
    env = make_env(cfg, num_envs=num_envs, seed=seed)
    vn = vecnorm_of(env)
    if vn is not None and vecnorm is not None:
        vn.load_state_dict(vecnorm)
        vn.freeze()
    return env


def configs_of(base: Any) -> dict[str, torch.Tensor]:
    """The configuration each env of ``base`` (a ThrowEnv) was last reset to, by column
    (``CONFIG_COLUMNS`` and ``OBS_COLUMNS``)."""
    q0 = base.initial_joints.float()
    config = {
        "q1": q0[:, 0], "q2": q0[:, 1], "q3": q0[:, 2],
        "r_t": base.targets[:, 0].float(), "z_t": base.targets[:, 1].float(),
    }
    true, seen = base.objects_true, base.objects_observed
    for i, f in enumerate(OBJECT_FIELDS):
        config[f] = true[:, i].float()
        config[f"{f}_obs"] = seen[:, i].float()
    return config


def run_episodes(env: Any, actor: Any, init: dict[str, torch.Tensor] | None = None,
                 actions: list[torch.Tensor] | None = None) -> pd.DataFrame:
    """One deterministic episode per env; returns its configuration and outcome per row.

    ``actions``: when a list, each step's action [N, J] is appended to it and the whole
    horizon runs (planning needs the full command), the outcome still frozen at each episode's end.
    """
    base = env.base_env
    if init:
        base.stage_reset(**init)
    td = env.reset()
    n = base.num_envs
    config = configs_of(base)
    final: dict[str, torch.Tensor] = {}
    finished = torch.zeros(n, dtype=torch.bool)
    steps = torch.zeros(n, dtype=torch.long)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(base.cfg.task.horizon):
            td = actor(td)
            if actions is not None:
                actions.append(td["action"].detach().cpu().clone())
            td = env.step(td)
            nxt = td["next"]
            out = nxt.select("done", "outcome", "step_count").cpu()
            done = out["done"].squeeze(-1) & ~finished
            for key, val in out["outcome"].items():
                v = val if val.shape[-1] > 1 else val.squeeze(-1)
                cur = final.setdefault(key, torch.zeros_like(v))
                cur[done] = v[done]
            steps[done] = out["step_count"].squeeze(-1)[done]
            finished |= done
            if finished.all() and actions is None:
                break
            td = nxt
    rows = {k: v.numpy() for k, v in config.items()}
    for key, v in final.items():
        if v.dim() == 2:
            rows[f"{key}_x"], rows[f"{key}_z"] = v[:, 0].numpy(), v[:, 1].numpy()
        else:
            rows[key] = v.numpy()
    rows["episode_steps"] = steps.numpy()
    df = pd.DataFrame(rows)
    for col in ("success", "crossed", "released", "arm_hit"):
        df[col] = df[col] > 0.5
    return df


def read_configs(path: Path) -> pd.DataFrame:
    """Configurations from a CSV; a clear error for missing columns or bad values."""
    if not path.is_file():
        raise FileNotFoundError(f"configs file not found: {path}")
    df = pd.read_csv(path)
    missing = [c for c in CONFIG_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing columns {missing} (need {CONFIG_COLUMNS})")
    bad = df[CONFIG_COLUMNS].isna().any(axis=1)
    if bad.any():
        raise ValueError(f"{path}: NaN in data line(s) {[int(i) + 2 for i in df.index[bad]]}")
    return df


def config_init(table: pd.DataFrame) -> dict[str, torch.Tensor]:
    """A configurations table (``CONFIG_COLUMNS``, optionally the observed object) as the
    ``stage_reset`` / ``run_profile`` keywords: q0, target, object[, object_obs], one row each."""
    init = {
        "q0": torch.tensor(table[["q1", "q2", "q3"]].to_numpy()),
        "target": torch.tensor(table[["r_t", "z_t"]].to_numpy()),
        "object": torch.tensor(table[list(OBJECT_FIELDS)].to_numpy()),
    }
    if all(c in table.columns for c in OBS_COLUMNS):
        init["object_obs"] = torch.tensor(table[OBS_COLUMNS].to_numpy())
    return init


class FixedConfigsEval:
    """Deterministic success of a policy under training on one fixed set of configurations.

    The configurations are sampled once from ``cfg``'s ranges and kept in ``path`` (CSV, the
    ``--configs`` format), so every evaluation of a run, also after ``--resume``, sees the same
    ones, and ``evaluate --configs path`` repeats any of them from a checkpoint.
    """

    def __init__(self, cfg: EnvConfig, num_configs: int, seed: int, path: Path):
        self.cfg, self.seed, self.path = cfg, seed, Path(path)
        if not self.path.is_file():
            env = make_env(cfg, num_envs=num_configs, seed=seed, normalize=False)
            env.reset()
            table = pd.DataFrame({k: v.numpy() for k, v in configs_of(env.base_env).items()})
            table.to_csv(self.path, index=False)
        self.table = read_configs(self.path)

    def __call__(self, actor: Any, vecnorm: dict[str, Any] | None) -> dict[str, float]:
        """``summarize`` of one deterministic episode per configuration, with the observation
        normalization frozen at ``vecnorm``."""
        env = frozen_env(self.cfg, len(self.table), self.seed, vecnorm)
        return summarize(run_episodes(env, actor, config_init(self.table)))


def summarize(df: pd.DataFrame) -> dict[str, float]:
    """The numbers summary.json holds."""
    released = df[df["released"]]
    return {
        "success_rate": float(df["success"].mean()),
        "num_configs": int(len(df)),
        "mean_error_m": float(df["error"].clip(upper=10.0).mean()),
        "median_error_m": float(df["error"].median()),
        "crossed_rate": float(df["crossed"].mean()),
        "arm_hit_rate": float(df["arm_hit"].mean()),
        "mean_max_ee_speed": float(df["max_ee_speed"].mean()),
        "mean_release_time_s": float(released["release_time"].mean()) if len(released) else math.nan,
        "mean_release_speed": float((released["release_vel_x"] ** 2 + released["release_vel_z"] ** 2).pow(0.5).mean())
        if len(released) else math.nan,
    }


def evaluate(checkpoint: str | Path, num_configs: int = 4096, seed: int = 0, out: str | Path | None = None,
             configs: str | Path | None = None, batch: int = 1024, overrides: list[str] | None = None,
             progress: bool = True) -> dict[str, Any]:
    """Evaluate ``checkpoint``; write summary.json and episodes.csv under ``out`` if given."""
    pol = Policy(checkpoint, overrides)
    frames = []
    if configs is not None:
        table = read_configs(Path(configs))
        chunks = [table.iloc[i:i + batch] for i in range(0, len(table), batch)]
    else:
        if num_configs < 1:
            raise ValueError(f"--num-configs must be >= 1, got {num_configs}")
        chunks = [None] * math.ceil(num_configs / batch)
    bar = tqdm(total=len(table) if configs is not None else num_configs, unit="configs", disable=not progress)
    for i, chunk in enumerate(chunks):
        n = len(chunk) if chunk is not None else min(batch, num_configs - i * batch)
        env, actor = pol.make_env(n, seed + i)
        frames.append(run_episodes(env, actor, None if chunk is None else config_init(chunk)))
        bar.update(n)
    bar.close()
    df = pd.concat(frames, ignore_index=True)
    summary = {**summarize(df), "checkpoint": str(pol.path), "seed": seed}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        df.to_csv(out / "episodes.csv", index=False)
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def main(argv: list[str] | None = None) -> None:
    """Command line."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--table3", action="store_true",
                   help="the paper's real-world table in simulation (np_throw.table3); env.* / plan.* overrides")
    p.add_argument("--num-configs", type=int, default=4096)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--configs", type=Path, default=None, help="CSV of configurations instead of sampling")
    p.add_argument("--batch", type=int, default=1024, help="configurations simulated at once")
    p.add_argument("overrides", nargs="*", help="env.key=value changes to the checkpoint's config")
    args = p.parse_args(argv)
    if args.table3:
        _table3(args)
        return
    try:
        s = evaluate(args.checkpoint, args.num_configs, args.seed, args.out, args.configs, args.batch, args.overrides,
                     progress=sys.stderr.isatty())
    except (FileNotFoundError, ValueError) as err:
        raise SystemExit(f"error: {err}") from err
    print(f"success rate {100 * s['success_rate']:.1f} % over {s['num_configs']} configurations "
          f"(mean error {s['mean_error_m']:.3f} m, max EE speed {s['mean_max_ee_speed']:.2f} m/s, "
          f"release at {s['mean_release_time_s']:.2f} s)")
    if args.out:
        print(f"wrote {args.out / 'summary.json'} and {args.out / 'episodes.csv'}")


def _table3(args: argparse.Namespace) -> None:
    """``--table3``: see np_throw.table3."""
    from np_throw.config import ConfigError, PlanConfig, load_section
    from np_throw.plan import PLAN_CONFIG
    from np_throw.table3 import table3

    try:
        plan = load_section(PlanConfig, "plan", PLAN_CONFIG, [o for o in args.overrides if o.startswith("plan.")])
        _, md = table3(args.checkpoint, args.out, plan, [o for o in args.overrides if o.startswith("env.")],
                       progress=sys.stderr.isatty())
    except (FileNotFoundError, ValueError, ConfigError) as err:
        raise SystemExit(f"error: {err}") from err
    print(md)
    if args.out:
        print(f"wrote {args.out / 'table3.csv'} and {args.out / 'table3.md'}")


if __name__ == "__main__":
    main()
