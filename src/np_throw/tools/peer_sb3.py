"""Our PPO's peer: Stable-Baselines3's PPO on the same task, the same budget and the same evaluation.

    pip install -e ".[peer]"
    python -m np_throw.tools.peer_sb3 --config cpu --run-dir runs/sb3_s0 train.seed=0
    python -m np_throw.tools.peer_sb3 --run-dir runs/sb3_s0 --resume       # continue (wall time adds up)
    python -m np_throw.tools.peer_sb3 --run-dir runs/sb3_s0 --eval-only --eval-seeds 0,1,2

SB3's PPO trains on :class:`np_throw.envs.gym_api.ThrowVectorEnv` (the same batched simulation,
reward and termination as ``np_throw.train``; SAME_STEP autoreset, as SB3's VecEnv wants it)
until ``train.max_wall_time_s`` or ``train.total_frames``, whichever comes first. What is
mapped from the config's ``train:`` section and what SB3 cannot express:

- num_envs, horizon (n_steps), minibatch_size, epochs, gamma, lmbda, clip, entropy_coef,
  critic_coef (vf_coef), max_grad_norm, seed, device; actor_hidden / critic_hidden (separate
  GELU MLPs), init_log_std; a Gaussian whose sample SB3 clips to the action bounds;
- lr: fixed at ``train.lr`` (SB3 has no KL-adaptive schedule; ``train.lr_schedule`` is ignored);
- observations normalized by ``VecNormalize`` (running mean and std, like our VecNorm) and
  returns scaled by it (in place of our value normalization);
- the critic sees the actor's observations: SB3's PPO has no privileged critic inputs.

Every rollout appends a row to ``RUN_DIR/progress.csv`` (frames, wall time, frames/s, the
success and error of the episodes that ended in it) and saves ``model.zip`` and
``vecnormalize.pkl``. At the end the deterministic policy is evaluated as ``np_throw.evaluate``
does (``np_throw.rollout.run_episodes``, the same fresh configurations for the same seeds, at
``--eval-timestep``, 1 kHz by default), into ``RUN_DIR/eval_seed<S>/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
import yaml

from np_throw.cli import int_list, run_main
from np_throw.config import to_dict
from np_throw.envs import POLICY_KEYS, make_env
from np_throw.envs.config import evaluation_config, load_env_config
from np_throw.train_config import Config, config_from_dict, load_config


def sb3() -> Any:
    """The stable_baselines3 module, or an ImportError that says how to install it."""
    try:
        import stable_baselines3
    except ImportError as err:
        raise ImportError("the SB3 peer needs stable-baselines3: pip install -e \".[peer]\"") from err
    return stable_baselines3


def sb3_vec_env(cfg: Config) -> Any:
    """``cfg``'s env as an SB3 ``VecEnv`` over one ``ThrowVectorEnv``."""
    from gymnasium.vector import AutoresetMode
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    from np_throw.envs.gym_api import ThrowVectorEnv

    class ThrowSB3VecEnv(VecEnv):
        """SB3's VecEnv protocol on the batched gymnasium env: ``terminal_observation`` and
        ``TimeLimit.truncated`` in the ended envs' infos, with their outcome (success, error)."""

        def __init__(self) -> None:
            self.venv = ThrowVectorEnv(cfg.env, num_envs=cfg.train.num_envs, seed=cfg.train.seed,
                                       autoreset_mode=AutoresetMode.SAME_STEP)
            super().__init__(self.venv.num_envs, self.venv.single_observation_space,
                             self.venv.single_action_space)
            self._actions: np.ndarray | None = None

        def reset(self) -> np.ndarray:
            seeds = [s for s in self._seeds if s is not None]
            obs, _ = self.venv.reset(seed=seeds[0] if seeds else None)
            self._reset_seeds()
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = actions

        def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
            obs, reward, term, trunc, info = self.venv.step(self._actions)
            done = term | trunc
            infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
            if done.any():
                final = info["final_info"]
                for i in np.flatnonzero(done):
                    infos[i] = {"terminal_observation": info["final_obs"][i],
                                "TimeLimit.truncated": bool(trunc[i] and not term[i]),
                                "success": bool(final["success"][i]), "error": float(final["error"][i])}
            return obs, reward.astype(np.float32), done, infos

        def close(self) -> None:
            self.venv.close()

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
            return [getattr(self.venv, method_name)(*args, **kwargs)]

        def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
            return [False] * len(self._get_indices(indices))

    return ThrowSB3VecEnv()


def make_ppo(cfg: Config, venv: Any) -> Any:
    """SB3's PPO with ``cfg.train``'s settings (the module docstring says which carry over)."""
    t = cfg.train
    policy_kwargs = {"net_arch": {"pi": list(t.actor_hidden), "vf": list(t.critic_hidden)},
                     "activation_fn": torch.nn.GELU, "log_std_init": t.init_log_std}
    return sb3().PPO("MlpPolicy", venv, learning_rate=t.lr, n_steps=t.horizon, batch_size=t.minibatch_size,
                     n_epochs=t.epochs, gamma=t.gamma, gae_lambda=t.lmbda, clip_range=t.clip,
                     ent_coef=t.entropy_coef, vf_coef=t.critic_coef, max_grad_norm=t.max_grad_norm,
                     normalize_advantage=t.normalize_advantage, policy_kwargs=policy_kwargs, seed=t.seed,
                     device=t.device, verbose=0)


def budget_callback(run_dir: Path, wall_budget: float | None, wall0: float, model_saver: Any) -> Any:
    """An SB3 callback that stops at the wall-time budget and logs/saves every rollout."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Budget(BaseCallback):
        def _on_training_start(self) -> None:
            self.t0, self.t_rollout = time.perf_counter(), time.perf_counter()
            self.ended: list[tuple[bool, float]] = []
            self.frames0 = self.num_timesteps

        @property
        def wall(self) -> float:
            return wall0 + time.perf_counter() - self.t0

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    self.ended.append((info["success"], info["error"]))
            return wall_budget is None or self.wall < wall_budget

        def _on_rollout_end(self) -> None:
            now = time.perf_counter()
            ok = np.array([s for s, _ in self.ended], dtype=float)
            err = np.array([e for _, e in self.ended], dtype=float)
            frames = self.num_timesteps
            row = {"frames": frames, "wall_time_s": round(self.wall, 1),
                   "fps": round(self.model.n_steps * self.model.n_envs / max(now - self.t_rollout, 1e-9), 1),
                   "episodes": len(ok), "success": float(ok.mean()) if len(ok) else math.nan,
                   "mean_error_m": float(np.minimum(err, 10.0).mean()) if len(err) else math.nan}
            path = run_dir / "progress.csv"
            pd.DataFrame([row]).to_csv(path, mode="a", header=not path.exists(), index=False)
            print(f"frames {frames:10d}  wall {row['wall_time_s']:7.0f} s  {row['fps']:6.0f} f/s  "
                  f"success {row['success']:.3f}  error {row['mean_error_m']:.2f} m", flush=True)
            model_saver(self.wall)
            self.ended, self.t_rollout = [], time.perf_counter()

    return Budget()


def train(cfg: Config, run_dir: Path, resume: bool) -> dict[str, Any]:
    """Train (or continue) SB3's PPO under ``cfg`` into ``run_dir``; returns the run state."""
    lib = sb3()
    from stable_baselines3.common.vec_env import VecNormalize

    state_path = run_dir / "state.json"
    state = json.loads(state_path.read_text()) if resume else {"wall_time_s": 0.0, "frames": 0}
    venv = sb3_vec_env(cfg)
    if resume:
        venv = VecNormalize.load(str(run_dir / "vecnormalize.pkl"), venv)
        model = lib.PPO.load(str(run_dir / "model.zip"), env=venv, device=cfg.train.device)
    else:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=cfg.train.gamma)
        model = make_ppo(cfg, venv)

    def save(wall: float) -> None:
        model.save(str(run_dir / "model.zip"))
        venv.save(str(run_dir / "vecnormalize.pkl"))
        state.update(wall_time_s=round(wall, 1), frames=int(model.num_timesteps))
        state_path.write_text(json.dumps(state))

    t = cfg.train
    remaining = t.total_frames - int(state["frames"])
    if remaining > 0 and (t.max_wall_time_s is None or state["wall_time_s"] < t.max_wall_time_s):
        cb = budget_callback(run_dir, t.max_wall_time_s, float(state["wall_time_s"]), save)
        model.learn(total_timesteps=remaining, callback=cb, reset_num_timesteps=not resume)
        save(cb.wall)
    venv.close()
    return state


def evaluate_sb3(run_dir: Path, cfg: Config, num_configs: int, seed: int, timestep: float,
                 batch: int = 1024) -> dict[str, Any]:
    """``np_throw.evaluate``'s deterministic evaluation of the SB3 policy of ``run_dir``: one
    episode on each of ``num_configs`` fresh configurations (the same ones as ``evaluate
    --seed seed``), at ``timestep``; writes ``run_dir/eval_seed<seed>/``."""
    lib = sb3()
    import pickle

    from np_throw.envs.gym_api import flat
    from np_throw.evaluate import summarize, write_evaluation
    from np_throw.rollout import run_episodes

    model = lib.PPO.load(str(run_dir / "model.zip"), device="cpu")
    with open(run_dir / "vecnormalize.pkl", "rb") as f:
        vn = pickle.load(f)
    env_cfg = evaluation_config(load_env_config(cfg.env, [f"env.sim.timestep={timestep}"]))

    def actor(td: Any) -> Any:
        obs = vn.normalize_obs(flat(td, POLICY_KEYS))
        act, _ = model.predict(obs, deterministic=True)
        return td.set("action", torch.as_tensor(act, dtype=torch.float32))

    frames = []
    for i in range(math.ceil(num_configs / batch)):
        n = min(batch, num_configs - i * batch)
        frames.append(run_episodes(make_env(env_cfg, num_envs=n, seed=seed + i, normalize=False), actor))
    df = pd.concat(frames, ignore_index=True)
    summary = {**summarize(df), "model": str(run_dir / "model.zip"), "seed": seed, "timestep": timestep}
    write_evaluation(df, summary, run_dir / f"eval_seed{seed}")
    return summary


def main(argv: list[str] | None = None) -> None:
    """Command line."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="a run config (env: and train:), or a shipped config's name")
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--resume", action="store_true", help="continue the run of --run-dir")
    p.add_argument("--eval-only", action="store_true", help="only evaluate the run's model")
    p.add_argument("--eval-configs", type=int, default=4096)
    p.add_argument("--eval-seeds", type=int_list, default=[0], help="comma-separated, e.g. 0,1,2")
    p.add_argument("--eval-timestep", type=float, default=0.001, help="s, the evaluation's physics step")
    p.add_argument("overrides", nargs="*", help="section.key=value, e.g. train.seed=1 train.max_wall_time_s=600")
    args = p.parse_args(argv)
    if args.eval_configs < 1:
        p.error("--eval-configs must be >= 1")
    sb3()
    saved = args.run_dir / "config.yaml"
    if args.resume or args.eval_only:
        if not saved.is_file():
            raise FileNotFoundError(f"{saved}: no SB3 peer run there to continue or evaluate")
        cfg = config_from_dict(yaml.safe_load(saved.read_text()))
        if args.overrides:
            cfg = load_config({"env": to_dict(cfg.env), "train": to_dict(cfg.train)}, args.overrides)
    else:
        if saved.exists():
            raise ValueError(f"{args.run_dir} already holds a run: pass --resume or choose another --run-dir")
        cfg = load_config(args.config, args.overrides)
        args.run_dir.mkdir(parents=True, exist_ok=True)
        saved.write_text(yaml.safe_dump({"env": to_dict(cfg.env), "train": to_dict(cfg.train)}, sort_keys=False))
    if not args.eval_only:
        state = train(cfg, args.run_dir, args.resume)
        print(f"trained: {state['frames']} frames in {state['wall_time_s']:.0f} s; {args.run_dir}")
    for s in args.eval_seeds:
        summ = evaluate_sb3(args.run_dir, cfg, args.eval_configs, s, args.eval_timestep)
        print(f"eval seed {s}: success {summ['success_rate']:.3f} on {summ['num_configs']} configurations, "
              f"median error {summ['median_error_m']:.3f} m")


if __name__ == "__main__":
    run_main(main)
