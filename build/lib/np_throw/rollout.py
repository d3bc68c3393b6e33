"""Rollout of a trained policy: a checkpoint's actor on its env stack with frozen observation
statistics, one deterministic episode per configuration, and the configuration tables
(``CONFIG_COLUMNS``) that ``evaluate --configs``, planning and Table III share.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from np_throw.config import apply_overrides
from np_throw.envs import make_env, vecnorm_of
from np_throw.envs.config import OBJECT_FIELDS, EnvConfig
from np_throw.modules import make_actor
from np_throw.train_config import Config, config_from_dict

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
        self.cfg: Config = config_from_dict(data)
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
