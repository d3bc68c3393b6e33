"""The throwing task as gymnasium environments, over the same batched simulation.

``ThrowVectorEnv`` is a ``gymnasium.vector.VectorEnv`` of N simulations stepped together by
``mujoco.batch`` (the TorchRL stack of :func:`np_throw.envs.make_env` underneath, without its
observation normalization: gymnasium users bring their own, e.g. SB3's ``VecNormalize``);
``ThrowGymEnv`` is one simulation as a ``gymnasium.Env``. Both:

- observe the policy keys flattened into one float32 vector (q, qd, qdd, object, target,
  last action, in :data:`np_throw.envs.POLICY_KEYS` order);
- act with the normalized joint jerk in [-1, 1]^J (clipped, as the TorchRL env does; NaN or a
  wrong shape raise the same ValueError);
- give the TorchRL env's reward, termination (the outcome, a collision or the task's horizon)
  and truncation (a numerical failure);
- put the privileged critic observations (``info["critic"]``) and the episode outcome
  (``info["success"]``, ``info["error"]``, ...) in ``info``.

Configurations come from one generator for the whole batch: ``reset(seed=s)`` reseeds it, and
``reset(options={"q0" | "target" | "object" | "object_obs": array})`` fixes the next reset's
configuration (rows per env, or one row for all), as ``ThrowEnv.stage_reset`` does;
``options["reset_mask"]`` resets only some envs. Registered as ``np_throw/Throw-v0`` by
``import np_throw``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from tensordict import TensorDictBase
from torchrl.data import Bounded
from torchrl.envs.utils import step_mdp

from np_throw import ENV_ID, register_gym
from np_throw.envs.config import EnvConfig, load_env_config
from np_throw.envs.throw_env import BOOL_OUTCOMES, OUTCOME_KEYS, ThrowEnv

__all__ = ["ENV_ID", "ThrowGymEnv", "ThrowVectorEnv", "make_gym_env", "make_gym_vector_env"]
STAGE_KEYS = ("q0", "target", "object", "object_obs")
FINAL_KEYS = ("final_obs", "final_info")


def config_of(cfg: EnvConfig | str | dict | None, overrides: dict[str, Any]) -> EnvConfig:
    """``cfg`` with keyword overrides ``section__field=value`` (``task__horizon=16`` sets
    ``env.task.horizon``)."""
    items = [f"env.{k.replace('__', '.')}={v}" for k, v in overrides.items()]
    return load_env_config(cfg, items)


def _box(specs: list[Any]) -> gym.spaces.Box:
    """One float32 Box of the flattened specs (their bounds where they are Bounded)."""
    lows, highs = [], []
    for s in specs:
        d = int(np.prod(s.shape[1:]))
        if isinstance(s, Bounded):
            lows.append(s.space.low[0].reshape(-1).cpu().numpy())
            highs.append(s.space.high[0].reshape(-1).cpu().numpy())
        else:
            lows.append(np.full(d, -np.inf))
            highs.append(np.full(d, np.inf))
    return gym.spaces.Box(np.concatenate(lows).astype(np.float32), np.concatenate(highs).astype(np.float32),
                          dtype=np.float32)


def flat(td: TensorDictBase, keys: list) -> np.ndarray:
    """The entries ``keys`` of ``td`` [N, ...] as one float32 array [N, D]."""
    n = td.batch_size[0]
    return torch.cat([td.get(k).reshape(n, -1).float() for k in keys], -1).cpu().numpy()


class ThrowVectorEnv(VectorEnv):
    """N throwing simulations as one gymnasium vector env (see the module docstring).

    Args:
        cfg: an EnvConfig, a YAML path, a dict, or None for the paper's settings.
        num_envs: N.
        seed: the first seed of the configuration generator (``reset(seed=...)`` reseeds it).
        autoreset_mode: gymnasium's NEXT_STEP (default: the step after an episode's end resets
            that env, ignoring its action, with reward 0), SAME_STEP (the ending step returns the
            reset observation, the last one in ``info["final_obs"]``) or DISABLED.
        render_mode: None or "rgb_array" (the side camera, one frame per env).
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, cfg: EnvConfig | str | dict | None = None, num_envs: int = 16, seed: int | None = 0,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, render_mode: str | None = None):
        from np_throw.envs import CRITIC_OBS_KEYS, POLICY_KEYS, make_env

        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.cfg = load_env_config(cfg)
        if render_mode is not None and self.cfg.sim.backend != "batch":
            raise ValueError(f"render_mode={render_mode!r} needs env.sim.backend=batch (got {self.cfg.sim.backend!r})")
        self.env = make_env(self.cfg, num_envs=num_envs, seed=seed, normalize=False)
        self.base: ThrowEnv = self.env.base_env
        self.num_envs = self.base.num_envs
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = render_mode
        self.policy_keys, self.critic_keys = list(POLICY_KEYS), list(CRITIC_OBS_KEYS)
        obs_spec = self.env.observation_spec
        self.single_observation_space = _box([obs_spec[k] for k in self.policy_keys])
        self.single_critic_space = _box([obs_spec[k] for k in self.critic_keys])
        j = self.base.n_joints
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (j,), dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._root: TensorDictBase | None = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._renderer = None

    # ------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all envs (or ``options["reset_mask"]``'s), drawing configurations from the
        generator (reseeded by ``seed``) or fixing them from ``options``."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        unknown = set(options) - set(STAGE_KEYS)
        if unknown:
            raise ValueError(f"reset options: unknown {sorted(unknown)}; expected reset_mask or {list(STAGE_KEYS)}")
        if seed is not None:
            if not isinstance(seed, int | np.integer):
                raise ValueError(f"seed: one int seeds the whole batch's configurations, got {seed!r}")
            self.env.set_seed(int(seed))
        if options:
            try:
                self.base.stage_reset(**options)
            except ValueError as err:
                raise ValueError(f"reset options: {err}") from None
        if mask is None or self._root is None:
            self._root = self.env.reset()
            self._autoreset[:] = False
        else:
            mask = np.asarray(mask)
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(f"reset_mask: expected a bool array of shape ({self.num_envs},), "
                                 f"got {mask.dtype} {mask.shape}")
            self._root = self._reset_some(self._root, mask)
            self._autoreset[mask] = False
        return flat(self._root, self.policy_keys), self._info(self._root)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step all N simulations with ``actions`` [N, J] (normalized jerk)."""
        if self._root is None:
            raise RuntimeError("call reset() before step()")
        a = torch.as_tensor(np.asarray(actions))
        if a.ndim != 2 or a.shape[0] != self.num_envs:
            raise ValueError(f"action: expected shape ({self.num_envs}, {self.single_action_space.shape[0]}), "
                             f"got {tuple(a.shape)}")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset.any():
            raise RuntimeError(f"envs {np.flatnonzero(self._autoreset).tolist()} have ended: reset them "
                               "before stepping again (autoreset is disabled)")
        td = self.env.step(self._root.set("action", a.to(self.env.device)))
        nxt = td.get("next")
        obs = flat(nxt, self.policy_keys)
        reward = nxt.get("reward")[:, 0].cpu().numpy().astype(np.float64)
        term = nxt.get("terminated")[:, 0].cpu().numpy().copy()
        trunc = nxt.get("truncated")[:, 0].cpu().numpy().copy()
        info = self._info(nxt)
        root = step_mdp(td, keep_other=True, exclude_action=True)
        ended = term | trunc
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._autoreset.any():
            # the envs that ended last step start anew: their results are their reset's
            m = self._autoreset
            root = self._reset_some(root, m)
            obs[m] = flat(root, self.policy_keys)[m]
            reward[m], term[m], trunc[m] = 0.0, False, False
            fresh = self._info(root)
            for k, v in info.items():
                v[m] = fresh[k][m]
            ended = term | trunc
        elif self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final = np.full(self.num_envs, None, dtype=object)  # gymnasium's: one array per ended env
            for i in np.flatnonzero(ended):
                final[i] = obs[i].copy()
            info["final_obs"] = final
            keys = [k for k in info if not k.startswith("_") and k not in FINAL_KEYS]
            info["final_info"] = {**{k: info[k].copy() for k in keys}, **{"_" + k: ended.copy() for k in keys}}
            info["_final_obs"], info["_final_info"] = ended.copy(), ended.copy()
            root = self._reset_some(root, ended)
            obs[ended] = flat(root, self.policy_keys)[ended]
            fresh = self._info(root)
            for k in keys:
                info[k][ended] = fresh[k][ended]
        self._root = root
        self._autoreset = ended.copy()
        return obs, reward, term, trunc, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """RGB frames [H, W, 3] of every env from the side camera (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        from np_throw.planning.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.base.sim.batch.get_model(0))
        sim, targets = self.base.sim, self.base.targets.numpy()
        return tuple(self._renderer.render(sim.batch.get_model(i, self._renderer.model),
                                           sim.batch.get_data(i, self._renderer.data), target=targets[i],
                                           radius=self.cfg.task.success_radius) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        """Free the renderer's GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------ helpers

    def _reset_some(self, root: TensorDictBase, mask: np.ndarray) -> TensorDictBase:
        """``root`` with the envs of ``mask`` reset (TorchRL's partial reset)."""
        root.set("_reset", torch.as_tensor(mask, device=root.device).reshape(self.num_envs, 1))
        return self.env.reset(root)

    def _info(self, td: TensorDictBase) -> dict[str, Any]:
        """The critic observations and the outcome of ``td``, gymnasium-style (``_key``: which
        envs have ``key``; all of them here)."""
        info: dict[str, Any] = {"critic": flat(td, self.critic_keys)}
        out = td.get("outcome")
        for k, d in OUTCOME_KEYS.items():
            v = out.get(k).cpu().numpy()
            info[k] = v[:, 0].astype(bool if k in BOOL_OUTCOMES else np.float64) \
                if d == 1 else v.astype(np.float64)
        for k in list(info):
            info["_" + k] = np.ones(self.num_envs, dtype=bool)
        return info


class ThrowGymEnv(gym.Env):
    """One throwing simulation as a ``gymnasium.Env`` (a ``ThrowVectorEnv`` of one, without
    autoreset). ``info["critic"]`` holds the privileged observations; the outcome keys the
    episode's result."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, cfg: EnvConfig | str | dict | None = None, seed: int | None = 0,
                 render_mode: str | None = None):
        self.vec = ThrowVectorEnv(cfg, num_envs=1, seed=seed, autoreset_mode=AutoresetMode.DISABLED,
                                  render_mode=render_mode)
        self.cfg = self.vec.cfg
        self.metadata = {**self.metadata, "render_fps": self.cfg.sim.policy_rate}
        self.render_mode = render_mode
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new episode: a configuration drawn (reseeded by ``seed``) or fixed by ``options``."""
        super().reset(seed=seed)
        obs, info = self.vec.reset(seed=seed, options=options)
        return obs[0], self._one(info)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One policy step with ``action`` [J] (normalized jerk)."""
        a = np.asarray(action)
        if a.ndim != 1:
            raise ValueError(f"action: expected shape ({self.action_space.shape[0]},), got {a.shape}")
        obs, reward, term, trunc, info = self.vec.step(a[None])
        return obs[0], float(reward[0]), bool(term[0]), bool(trunc[0]), self._one(info)

    def render(self) -> np.ndarray | None:
        """An RGB frame [H, W, 3] from the side camera (``render_mode="rgb_array"``)."""
        frames = self.vec.render()
        return None if frames is None else frames[0]

    def close(self) -> None:
        """Free the renderer."""
        self.vec.close()

    @staticmethod
    def _one(info: dict[str, Any]) -> dict[str, Any]:
        return {k: (v[0].item() if np.ndim(v[0]) == 0 else v[0]) for k, v in info.items() if not k.startswith("_")}


def make_gym_env(cfg: EnvConfig | str | dict | None = None, seed: int | None = 0, render_mode: str | None = None,
                 **overrides: Any) -> ThrowGymEnv:
    """One throwing simulation as a gymnasium env; ``overrides``: ``section__field=value``."""
    return ThrowGymEnv(config_of(cfg, overrides), seed=seed, render_mode=render_mode)


def make_gym_vector_env(cfg: EnvConfig | str | dict | None = None, num_envs: int = 16, seed: int | None = 0,
                        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                        render_mode: str | None = None, **overrides: Any) -> ThrowVectorEnv:
    """N throwing simulations on one ``mujoco.batch`` as a gymnasium vector env; ``overrides``:
    ``section__field=value``."""
    return ThrowVectorEnv(config_of(cfg, overrides), num_envs=num_envs, seed=seed, autoreset_mode=autoreset_mode,
                          render_mode=render_mode)


register_gym()  # done by ``import np_throw`` already; kept for a reloaded gymnasium registry
