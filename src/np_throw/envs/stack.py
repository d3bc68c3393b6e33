"""The TorchRL throwing env with its transform stack (``make_env``) and its gymnasium forms."""

from __future__ import annotations

from pathlib import Path

import torch
from torchrl.envs import CatFrames, Compose, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.transforms import VecNormV2

from np_throw.envs.config import EnvConfig, load_env_config
from np_throw.envs.normalization import RunningNorm
from np_throw.envs.throw_env import CRITIC_KEYS, ThrowEnv
from np_throw.envs.transforms import LAST_ACTION_KEY, POLICY_STATE_KEYS, JerkIntegrator

POLICY_KEYS = [*POLICY_STATE_KEYS, ("policy", "object"), ("policy", "target"), LAST_ACTION_KEY]
CRITIC_OBS_KEYS = [("critic", k) for k in CRITIC_KEYS]


def make_integrator(cfg: EnvConfig, joint_index: list[int], dt: float | None = None) -> JerkIntegrator:
    """The JerkIntegrator of ``cfg`` at the sim rate (or at another step ``dt``)."""
    r = cfg.robot
    step = cfg.sim.timestep if dt is None else dt
    n_sub = int(round(1.0 / (cfg.sim.policy_rate * step)))
    return JerkIntegrator(dt=step, n_sub=n_sub, jerk_limit=r.jerk_limit, qd_limit=r.qd_limit,
                          qdd_limit=r.qdd_limit, joint_index=joint_index, action_type=cfg.task.action_type,
                          brake_omega=cfg.task.brake_omega if cfg.task.brake_when_clear else None)


def make_env(cfg: EnvConfig | str | Path | dict | None = None, num_envs: int = 16, seed: int | None = 0,
             device: str | torch.device | None = None, normalize: bool = True,
             overrides: list[str] | None = None) -> TransformedEnv:
    """``TransformedEnv(ThrowEnv, Compose(JerkIntegrator, [CatFrames], VecNorm, StepCounter, RewardSum))``.

    cfg: an EnvConfig, a YAML path (its ``env:`` section), a dict, or None for the paper's;
    overrides: ``env.key=value`` strings applied on top (e.g. ``"env.sim.timestep=0.001"``).
    The observation normalization keeps running statistics over the batch (RunningNorm, a
    VecNormV2; its decay ``task.obs_norm_decay``, 1.0: the whole run);
    freeze it for evaluation with ``vecnorm_of(env).freeze()``.
    """
    cfg = load_env_config(cfg, overrides)
    base = ThrowEnv(cfg, num_envs=num_envs, seed=seed, device=device)
    transforms = [make_integrator(cfg, base.active)]
    if cfg.task.obs_history > 1:
        hist = [*POLICY_STATE_KEYS, LAST_ACTION_KEY]
        transforms.append(CatFrames(N=cfg.task.obs_history, dim=-1, in_keys=hist, out_keys=hist))
    if normalize:
        transforms.append(RunningNorm(in_keys=POLICY_KEYS + CRITIC_OBS_KEYS, reduce_batch_dims=True,
                                      decay=cfg.task.obs_norm_decay))
    transforms += [StepCounter(), RewardSum()]  # the base env ends episodes at task.horizon (terminated)
    return TransformedEnv(base, Compose(*transforms))


def vecnorm_of(env: TransformedEnv) -> VecNormV2 | None:
    """The observation-normalization transform of a ``make_env`` stack, if any."""
    for t in env.transform:
        if isinstance(t, VecNormV2):
            return t
    return None


def make_gym_env(cfg: EnvConfig | str | Path | dict | None = None, **kwargs: object) -> object:
    """One throwing simulation as a ``gymnasium.Env`` (needs gymnasium; see
    :mod:`np_throw.envs.gym_api`); ``kwargs``: seed, render_mode and ``section__field=value`` overrides."""
    from np_throw.envs.gym_api import make_gym_env as make

    return make(cfg, **kwargs)


def make_gym_vector_env(cfg: EnvConfig | str | Path | dict | None = None, num_envs: int = 16,
                        **kwargs: object) -> object:
    """N throwing simulations on one ``mujoco.batch`` as a ``gymnasium.vector.VectorEnv`` (see
    :mod:`np_throw.envs.gym_api`); ``kwargs``: seed, autoreset_mode, render_mode and overrides."""
    from np_throw.envs.gym_api import make_gym_vector_env as make

    return make(cfg, num_envs=num_envs, **kwargs)
