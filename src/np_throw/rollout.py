"""Rollout of a trained policy: a checkpoint's actor on its env stack with frozen observation
statistics, one deterministic episode per configuration, and the configuration tables
(``CONFIG_COLUMNS``) that ``evaluate --configs``, planning and Table III share.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from np_throw.checkpoint import load_module_state, read_checkpoint
from np_throw.config import ConfigError, apply_overrides, check_sections
from np_throw.envs import make_env, vecnorm_of
from np_throw.envs.config import OBJECT_FIELDS, EnvConfig, config_limits, evaluation_config
from np_throw.envs.sampling import sample_configs
from np_throw.envs.scripted import brake
from np_throw.envs.throw_env import BOOL_OUTCOMES
from np_throw.modules import make_actor
from np_throw.motion import arm_motion
from np_throw.numerics import inference_dtype
from np_throw.tables import read_table
from np_throw.train_config import Config, config_from_dict

CONFIG_COLUMNS = ["q1", "q2", "q3", "r_t", "z_t", *OBJECT_FIELDS]
OBS_COLUMNS = [f"{f}_obs" for f in OBJECT_FIELDS]


class Policy:
    """A trained actor with its env settings and frozen normalization statistics, at the physics
    step its run evaluated at (``train.eval_timestep``, where set; ``at_eval_timestep=False``: the
    one it trained at) unless ``overrides`` name one."""

    def __init__(self, checkpoint: str | Path, overrides: list[str] | None = None, matmul_dtype: str | None = None,
                 at_eval_timestep: bool = True):
        path = Path(checkpoint)
        self.ck = read_checkpoint(path)
        check_sections(overrides, ("env",), "a trained policy")
        eval_dt = (self.ck["config"].get("train") or {}).get("eval_timestep") if at_eval_timestep else None
        at_eval = [] if eval_dt is None else [f"env.sim.timestep={eval_dt}"]
        data = apply_overrides(copy.deepcopy(self.ck["config"]), at_eval + list(overrides or []))
        try:
            self.cfg: Config = config_from_dict(data)
        except ConfigError as err:
            raise ConfigError(f"{path}: its config: {err}") from None
        self.path = path
        self.matmul_dtype = matmul_dtype  # None: the checkpoint's, or float32 where that is faster here

    def make_env(self, num_envs: int, seed: int) -> Any:
        """The trained env stack with frozen statistics, and the actor on it."""
        env = frozen_env(self.cfg.env, num_envs, seed, self.ck.get("vecnorm"))
        t = self.cfg.train
        trained = self.ck.get("numerics", {}).get("chosen", t.matmul_dtype)  # "auto" runs record their pick
        dtype = self.matmul_dtype or inference_dtype(trained, t.actor_hidden, num_envs)
        actor = make_actor(env, t.actor_hidden, t.init_log_std, matmul_dtype=dtype, action_dist=t.action_dist)
        self.used_dtype = dtype
        load_module_state(actor, self.ck["actor"], self.path, "actor")
        actor.eval()
        return env, actor


def frozen_env(cfg: EnvConfig, num_envs: int, seed: int, vecnorm: dict[str, Any] | None) -> Any:
    """A ``make_env`` stack whose observation normalization holds ``vecnorm`` (a VecNormV2
    state dict, e.g. a checkpoint's) and is frozen there; flights are simulated to their real
    outcome (``evaluation_config``)."""
    env = make_env(evaluation_config(cfg), num_envs=num_envs, seed=seed)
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


def sample_table(cfg: EnvConfig, n: int, seed: int) -> pd.DataFrame:
    """The n configurations (``CONFIG_COLUMNS`` and ``OBS_COLUMNS``) that a ThrowEnv of ``cfg``
    with ``seed`` draws at its first reset (the ones ``evaluate --seed`` runs), without building it."""
    true, est, target, q0 = sample_configs(cfg, n, torch.Generator().manual_seed(int(seed)))
    cols = {"q1": q0[:, 0], "q2": q0[:, 1], "q3": q0[:, 2], "r_t": target[:, 0], "z_t": target[:, 1],
            **true, **{f"{f}_obs": est[f] for f in OBJECT_FIELDS}}
    return pd.DataFrame({k: v.numpy() for k, v in cols.items()})


def run_episodes(env: Any, actor: Any, init: dict[str, torch.Tensor] | None = None,
                 actions: list[torch.Tensor] | None = None) -> pd.DataFrame:
    """One deterministic episode per env over the whole horizon; returns its configuration,
    outcome (frozen at the episode's end) and arm motion (``np_throw.motion``) per row.

    Once an env's episode has ended its arm brakes (``np_throw.envs.scripted.brake``) for the
    rest of the horizon, as a planned stream does; with ``task.brake_when_clear`` the integrator
    brakes from the step its object is clear (column ``brake_step``, -1: never). ``actions``:
    when a list, each step's action [N, J] (the policy's, then the braking) is appended to it
    (planning needs the full command, and ``brake_step``).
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
    jerk_limit, dt = base.cfg.robot.jerk_limit, base.policy_dt
    brake_clear = base.cfg.task.brake_when_clear
    brake_step = torch.full((n,), -1)  # the first step the integrator braked (task.brake_when_clear)
    qd, qdd = [], [td["integrator", "x"][:, 2].cpu().double()]
    params = next(iter(actor.parameters()), None) if hasattr(actor, "parameters") else None
    actor_device = env.device if params is None else params.device
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for k in range(base.cfg.task.horizon):
            x = td["integrator", "x"]
            td = actor(td) if actor_device == env.device else actor(td.to(actor_device)).to(env.device)
            if brake_clear:  # from here on the integrator brakes (whatever the action)
                clear = td["outcome", "clear"].squeeze(-1).cpu() > 0.5
                brake_step = torch.where(clear & (brake_step < 0), k, brake_step)
            if finished.any():
                stop = brake(x[:, 1], x[:, 2], jerk_limit).to(td["action"].dtype)
                td["action"] = torch.where(finished[:, None].to(stop.device), stop, td["action"])
            if actions is not None:
                actions.append(td["action"].detach().cpu().clone())
            td = env.step(td)
            nxt = td["next"]
            out = nxt.select("done", "outcome", "step_count").cpu()
            state = nxt["integrator", "x"].cpu().double()
            qd.append(state[:, 1])
            qdd.append(state[:, 2])
            done = out["done"].squeeze(-1) & ~finished
            for key, val in out["outcome"].items():
                v = val if val.shape[-1] > 1 else val.squeeze(-1)
                cur = final.setdefault(key, torch.zeros_like(v))
                cur[done] = v[done]
            steps[done] = out["step_count"].squeeze(-1)[done]
            finished |= done
            td = nxt
    rows = {k: v.numpy() for k, v in config.items()}
    for key, v in final.items():
        if v.dim() == 2:
            rows[f"{key}_x"], rows[f"{key}_z"] = v[:, 0].numpy(), v[:, 1].numpy()
        else:
            rows[key] = v.numpy()
    rows["episode_steps"] = steps.numpy()
    rows["brake_step"] = brake_step.numpy()
    acc = torch.stack(qdd, 1).numpy()
    rows.update(arm_motion(torch.stack(qd, 1).numpy(), np.diff(acc, axis=1) / dt, dt, rows["release_time"],
                           rows["released"] > 0.5, base.cfg.task.rest_speed))
    df = pd.DataFrame(rows)
    for col in BOOL_OUTCOMES:
        df[col] = df[col] > 0.5
    return df


def read_configs(path: Path, cfg: EnvConfig | None = None) -> pd.DataFrame:
    """Configurations from a CSV (``CONFIG_COLUMNS``, optionally ``OBS_COLUMNS``); a clear error,
    with the line, for a missing column, a cell that is not a finite number, and (given the env
    config ``cfg``) a row beyond the task's physical limits."""
    path = Path(path)
    df = read_table(path, CONFIG_COLUMNS, "configurations", optional=OBS_COLUMNS)
    some = [c for c in OBS_COLUMNS if c in df.columns]
    if some and len(some) < len(OBS_COLUMNS):
        raise ValueError(f"{path}:1: has {some} but not {[c for c in OBS_COLUMNS if c not in some]}: the observed "
                         "object is given whole or not at all")
    if cfg is not None:
        check_configs(df, cfg, path)
    return df


def check_configs(df: pd.DataFrame, cfg: EnvConfig, path: str | Path) -> None:
    """Raise ValueError naming the first row (file line) and column beyond ``config_limits``
    (the observed object's ``*_obs`` columns, where there are any, within the true ones' limits)."""
    limits = config_limits(cfg)
    limits.update({f"{f}_obs": limits[f] for f in OBJECT_FIELDS if f"{f}_obs" in df.columns})
    for col, (lo, hi) in limits.items():
        v = df[col].to_numpy(dtype=np.float64)
        bad = (v < lo) | (v > hi)
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(f"{path}:{k + 2}: {col} = {v[k]:g} is outside its physical range [{lo:g}, {hi:g}]")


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
