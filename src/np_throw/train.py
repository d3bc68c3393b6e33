"""PPO training: ``python -m np_throw.train --config configs/<name>.yaml [key=value ...]``.

TorchRL throughout: a ``Collector`` over ``make_env``, ``GAE``, ``ClipPPOLoss`` (with the
additions of :mod:`np_throw.ppo_loss`), a Gaussian ``ProbabilisticActor`` on the policy keys
(``train.action_dist``: ``normal``, clipped by the env, or the older ``tanh_normal``) and a
``ValueOperator`` critic that also reads the privileged keys. Each iteration appends a row to
``<run_dir>/progress.csv``; ``config.yaml`` (resolved) sits beside it; ``latest.pt`` and
``best.pt`` are checkpoints (networks, optimizer, observation-normalization statistics,
counters); ``--resume`` continues a killed run from ``latest.pt``. With ``train.eval_every`` the
policy is also evaluated deterministically on a fixed set of configurations
(``eval_configs.csv``) and ``best.pt`` is the best of those evaluations. One process trains in a
run dir at a time (``train.lock``, :mod:`np_throw.run_lock`); a second is refused with the
holder's pid, and the lock of a killed run is taken over.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pandas as pd
import torch
import yaml
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs.transforms import RewardScaling
from torchrl.objectives.value import GAE
from tqdm import tqdm

from np_throw.checkpoint import (
    CheckpointError,
    UnreadableCheckpoint,
    load_module_state,
    read_checkpoint,
    upgrade_config,
)
from np_throw.cli import EXIT_INTERRUPTED, EXPECTED_ERRORS, fail
from np_throw.config import read_yaml, to_dict
from np_throw.curriculum import Curriculum
from np_throw.demos import Demonstrations, read_demos, timed_search
from np_throw.envs import make_env, vecnorm_of
from np_throw.envs.config import load_env_config
from np_throw.envs.target_focus import TargetFocus
from np_throw.evaluate import FixedConfigsEval
from np_throw.modules import make_actor, make_critic, mean_action, value_norm_of
from np_throw.numerics import PROBE_ROWS, resolve
from np_throw.paths import check_output_dir
from np_throw.ppo_loss import ThrowPPOLoss
from np_throw.run_lock import RunLock
from np_throw.train_config import Config, TrainConfig, load_config, staged_reward

# glibc maps and unmaps big tensors over and over on this machine kind; these made the
# PPO update 20-35 % faster in a measurement on a 2-core machine of this kind. They must be
# set before the process starts, so main() re-executes itself once with them.
MALLOC_ENV = {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": "68719476736", "MALLOC_TOP_PAD_": "1073741824"}
CHECKPOINT_KEYS = ("actor", "critic", "iteration", "frames", "wall", "lr", "best_success")  # what a resume needs
TMP_SUFFIX = ".tmp"  # a file being written; renamed into place when complete
PROGRESS_COLUMNS = [
    "iteration", "frames", "wall_time_s", "frames_per_s", "episodes", "mean_return", "mean_episode_length",
    "success_rate", "mean_error_m", "loss_objective", "loss_critic", "loss_entropy", "loss_bounds", "kl", "kl_approx",
    "entropy", "lr",
    "action_std", "curriculum_level", "reward_stage", "imitation_weight", "imitation_mse", "collect_s", "update_s",
    "eval_success", "eval_error_m", "eval_s",
]
DEMOS_FILE = "demos.csv"  # a run's searched demonstrations (train.demos), read again on --resume
PRETRAIN_ROWS = 16384  # demonstration steps per behaviour-cloning step before the first batch (at most)

# progress.csv column -> ThrowPPOLoss output it averages over the minibatches ("kl" is the exact KL
# between the collecting and the current Gaussians, which drives the adaptive lr)
LOSS_LOGS = {"loss_objective": "loss_objective", "loss_critic": "loss_critic", "loss_entropy": "loss_entropy",
             "loss_bounds": "loss_bounds", "kl": "kl_exact", "kl_approx": "kl_approx", "entropy": "entropy_gaussian"}


def _mean(values: list[torch.Tensor]) -> float:
    """The mean of scalar tensors, summed in float64 in order (0.0 for none): one host sync."""
    return float(sum(v.double() for v in values) / max(1, len(values)))


def linear_lr(t: TrainConfig, frames: int, wall: float) -> float:
    """``train.lr_schedule: linear``: the rate after ``frames`` frames and ``wall`` s of training,
    from ``lr`` down to ``lr_end`` over the budget (the nearer of total_frames and max_wall_time_s)."""
    done = frames / t.total_frames
    if t.max_wall_time_s is not None:
        done = max(done, wall / t.max_wall_time_s)
    return t.lr_end + (t.lr - t.lr_end) * max(0.0, 1.0 - done)


def resolve_device(name: str) -> torch.device:
    """The configured device; cuda only when asked for and present."""
    if name.startswith("cuda") and not torch.cuda.is_available():
        print(f"warning: {name} asked for but not available, using cpu", file=sys.stderr)
        return torch.device("cpu")
    return torch.device(name)


class Trainer:
    """One PPO run: builds env, networks, collector and loss from a Config."""

    def __init__(self, cfg: Config, run_dir: Path, matmul_dtype: str | None = None):
        """``matmul_dtype``: the numerics a resumed run picked before (None: ``train.matmul_dtype``)."""
        self.cfg, self.run_dir = cfg, Path(run_dir)
        t = cfg.train
        torch.manual_seed(t.seed)
        self.device = resolve_device(t.device)
        self.env = make_env(cfg.env, num_envs=t.num_envs, seed=t.seed)
        if t.reward_scale != 1.0:  # after RewardSum: episode returns are logged unscaled
            self.env.append_transform(RewardScaling(loc=0.0, scale=t.reward_scale))
        self.numerics = resolve(matmul_dtype or t.matmul_dtype, t.actor_hidden, min(t.minibatch_size, PROBE_ROWS),
                                self.device)
        print(self.numerics.line(), flush=True)
        if (warning := self.numerics.warning()) is not None:
            print(warning, file=sys.stderr, flush=True)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        dtype = self.numerics.chosen
        self.actor = make_actor(self.env, t.actor_hidden, t.init_log_std, self.device, dtype, t.action_dist)
        self.critic = make_critic(self.env, t.critic_hidden, self.device, dtype, t.value_norm)
        self.gae = GAE(gamma=t.gamma, lmbda=t.lmbda, value_network=self.critic, average_gae=False)
        self.loss = ThrowPPOLoss(self.actor, self.critic, clip=t.clip, entropy_coef=t.entropy_coef,
                                 critic_coef=t.critic_coef, normalize_advantage=t.normalize_advantage,
                                 bounds_coef=t.bounds_coef if t.action_dist == "normal" else 0.0,
                                 bounds_soft=t.bounds_soft)
        actor_params, critic_params = list(self.actor.parameters()), list(self.critic.parameters())
        if t.critic_lr is None:  # one optimizer at the actor's (KL-driven) rate
            self.optim = torch.optim.Adam(actor_params + critic_params, lr=t.lr)
            self.critic_optim = None
            self.clip_groups = [(actor_params + critic_params, t.max_grad_norm)]
        else:  # the critic apart: its own fixed rate and gradient clip
            self.optim = torch.optim.Adam(actor_params, lr=t.lr)
            self.critic_optim = torch.optim.Adam(critic_params, lr=t.critic_lr)
            self.clip_groups = [(actor_params, t.max_grad_norm), (critic_params, t.critic_max_grad_norm)]
        self.lr = t.lr
        self.iteration, self.frames, self.wall = 0, 0, 0.0
        self.best_success = -1.0
        self.curriculum = (Curriculum(cfg.env, t.curriculum, t.curriculum_threshold, t.curriculum_step)
                           if t.curriculum else None)
        self.apply_curriculum()
        base = self.env.base_env
        base.set_target_focus(TargetFocus(base.cfg.target.r, base.cfg.target.z, t.target_focus_bins,
                                          t.target_focus, t.target_focus_window) if t.target_focus > 0 else None)
        self.reward_stage = 0
        self.apply_reward_schedule()
        self.demos, self.demo_search_s = self.make_demos() if t.demos.enabled else (None, 0.0)
        self.evaluator = None
        if t.eval_every > 0:
            eval_env = load_env_config(cfg.env, [] if t.eval_timestep is None else
                                       [f"env.sim.timestep={t.eval_timestep}"])
            self.evaluator = FixedConfigsEval(eval_env, t.eval_configs, t.eval_seed, self.run_dir / "eval_configs.csv")

    # ------------------------------------------------------------ demonstrations

    def make_demos(self) -> tuple[Demonstrations, float]:
        """The run's demonstrations: its ``demos.csv`` (a resumed run), ``train.demos.file``, or a
        search of ``train.demos.configs`` configurations; and the seconds a search took."""
        d, path = self.cfg.train.demos, self.run_dir / DEMOS_FILE
        search_s = 0.0
        if path.is_file():
            table = read_demos(path)
        elif d.file is not None:
            table = read_demos(d.file)
        else:
            print(f"searching demonstrations: {d.configs} configurations x {d.pop} profiles x {d.iters} "
                  f"generations", flush=True)
            table, search_s = timed_search(self.cfg.env, d.configs, d.pop, d.segments, d.iters, self.cfg.train.seed,
                                           d.warm_pop, d.warm_iters, d.warm_std)
        if not path.is_file():
            table.to_csv(path, index=False)
        demos = Demonstrations(self.cfg.env, table, self.cfg.train.seed, d.max_error)
        print(f"demonstrations: {len(demos.table)} of {len(table)} configurations solved"
              + ("" if d.max_error is None else f" or within {d.max_error} m") + f", {len(demos)} steps"
              + (f" (searched in {search_s:.0f} s)" if search_s else ""), flush=True)
        return demos, search_s

    def mean_action(self, td: TensorDictBase) -> torch.Tensor:
        """The actor's deterministic action for policy keys ``td`` (with gradients)."""
        return mean_action(self.actor, td, self.cfg.train.action_dist)

    def pretrain(self) -> None:
        """Behaviour-clone the demonstrations into the actor's mean before the first batch, with the
        observation normalization started from their observations."""
        d, demos = self.cfg.train.demos, self.demos
        vn = vecnorm_of(self.env)
        if vn is not None:
            demos.seed_normalization(vn)
        opt = torch.optim.Adam(self.actor.module[0].module.body.parameters(), lr=d.pretrain_lr)
        n = len(demos)
        with torch.no_grad():
            first = float(demos.error(self.mean_action, vn))
        for _ in range(d.pretrain_steps):
            rows = None if n <= PRETRAIN_ROWS else torch.randint(n, (PRETRAIN_ROWS,))
            err = demos.error(self.mean_action, vn, rows)
            opt.zero_grad(set_to_none=True)
            err.backward()
            opt.step()
        with torch.no_grad():
            last = float(demos.error(self.mean_action, vn))
        print(f"behaviour cloning: demonstration action error {first:.4f} -> {last:.4f} "
              f"({d.pretrain_steps} steps)", flush=True)

    # ------------------------------------------------------------ checkpoints

    def state(self) -> dict[str, Any]:
        """Everything needed to resume or evaluate."""
        vn = vecnorm_of(self.env)
        return {
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(), "optim": self.optim.state_dict(),
            "critic_optim": None if self.critic_optim is None else self.critic_optim.state_dict(),
            "vecnorm": None if vn is None else vn.state_dict(), "iteration": self.iteration, "frames": self.frames,
            "wall": self.wall, "lr": self.lr, "best_success": self.best_success, "config": to_dict(self.cfg),
            "curriculum_level": self.level, "numerics": asdict(self.numerics),
            "target_focus": None if (f := self.env.base_env.target_focus) is None else f.state_dict(),
            "rng": {"torch": torch.get_rng_state(), "env": self.env.base_env.generator.get_state(),
                    "cuda": torch.cuda.get_rng_state_all() if self.device.type == "cuda" else None},
        }

    def save(self, name: str) -> Path:
        """Write ``<run_dir>/<name>`` atomically (a temporary file, then a rename: a write that
        fails, e.g. on a full disk, leaves the previous checkpoint and no temporary file)."""
        path = self.run_dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(TMP_SUFFIX)
        try:
            torch.save(self.state(), tmp)
            os.replace(tmp, path)
        except BaseException as err:
            tmp.unlink(missing_ok=True)
            if isinstance(err, OSError):
                raise OSError(err.errno, f"writing the checkpoint {path} failed: {err.strerror}") from err
            raise
        return path

    def load(self, path: Path, ck: dict[str, Any] | None = None) -> None:
        """Restore networks, optimizer, normalization, counters and random-number streams from the
        checkpoint at ``path`` (``ck``: its contents, when already read); a CheckpointError naming
        the file when it is unreadable or does not fit this run."""
        ck = read_checkpoint(path, CHECKPOINT_KEYS) if ck is None else ck
        self.load_networks(path, ck)
        if "optim" in ck:
            try:
                self.optim.load_state_dict(ck["optim"])
                if self.critic_optim is not None and ck.get("critic_optim") is not None:
                    self.critic_optim.load_state_dict(ck["critic_optim"])
            except (ValueError, KeyError) as err:
                raise CheckpointError(f"{path}: its optimizer state does not fit this run ({err})") from None
        else:  # a shipped checkpoint (checkpoints/) keeps no optimizer state
            print(f"{path}: no optimizer state, Adam starts afresh", flush=True)
        self.iteration, self.frames, self.wall = ck["iteration"], ck["frames"], ck["wall"]
        self.lr, self.best_success = ck["lr"], ck["best_success"]
        if "rng" in ck:  # continue the random streams rather than restart them from train.seed
            torch.set_rng_state(ck["rng"]["torch"])
            self.env.base_env.generator.set_state(ck["rng"]["env"])
            cuda = ck["rng"].get("cuda")  # per GPU; restored only on the same number of GPUs
            if cuda is not None and self.device.type == "cuda" and len(cuda) == torch.cuda.device_count():
                torch.cuda.set_rng_state_all(cuda)
        if self.curriculum is not None:
            self.curriculum.level = float(ck.get("curriculum_level", 0.0))
            self.apply_curriculum()
        focus = self.env.base_env.target_focus
        if focus is not None and ck.get("target_focus") is not None:
            focus.load_state_dict(ck["target_focus"])
        self.apply_reward_schedule()

    def load_networks(self, path: Path, ck: dict[str, Any]) -> None:
        """Actor, critic and observation statistics from the checkpoint ``ck`` read from ``path``."""
        load_module_state(self.actor, ck["actor"], path, "actor")
        load_module_state(self.critic, ck["critic"], path, "critic")
        vn = vecnorm_of(self.env)
        if vn is not None and ck.get("vecnorm") is not None:
            vn.load_state_dict(ck["vecnorm"])

    def start_from(self, path: Path) -> None:
        """Start this run's networks, observation statistics and learning rate from the checkpoint
        at ``path`` (``train.init_from``); the optimizer, counters and random streams stay this run's."""
        ck = read_checkpoint(path, ("actor", "critic"))
        self.load_networks(path, ck)
        self.lr = float(ck.get("lr", self.lr))
        for group in self.optim.param_groups:
            group["lr"] = self.lr
        print(f"started from {path} (iteration {ck.get('iteration', '?')}), lr {self.lr:.2e}", flush=True)

    def apply_reward_schedule(self) -> None:
        """Give the env the reward weights of ``train.reward_schedule`` at the frames trained so
        far (the run's ``env.reward`` with every stage reached applied on top)."""
        if not self.cfg.train.reward_schedule:
            return
        reward, k = staged_reward(self.cfg.env.reward, self.cfg.train.reward_schedule, self.frames)
        self.env.base_env.set_reward(reward)
        if k != self.reward_stage:
            print(f"reward stage {k} from {self.frames} frames: "
                  f"{self.cfg.train.reward_schedule[k - 1].set if k else 'env.reward'}", flush=True)
        self.reward_stage = k

    def apply_curriculum(self) -> None:
        """Give the env the sampling ranges of the curriculum's level (no curriculum: nothing)."""
        if self.curriculum is not None:
            self.env.base_env.set_ranges(self.curriculum.ranges())

    @property
    def level(self) -> float:
        """Curriculum level (1: the full distribution, also without a curriculum)."""
        return 1.0 if self.curriculum is None else self.curriculum.level

    # ------------------------------------------------------------ one iteration

    def score(self, batch: TensorDictBase) -> torch.Tensor:
        """The actor's log-probabilities of the batch's stored actions, as the loss computes them
        (in minibatch-size chunks, the shapes the loss sees), shaped like the batch."""
        mb, flat = self.cfg.train.minibatch_size, batch.reshape(-1)
        keys = [*self.actor.in_keys, "action"]  # a shallow selection: get_dist's loc/scale stay out of batch
        chunks = [flat[i:i + mb].select(*keys) for i in range(0, flat.shape[0], mb)]
        return torch.cat([self.actor.get_dist(c).log_prob(c["action"]) for c in chunks]).reshape(batch.shape)

    def rescore(self, batch: TensorDictBase) -> None:
        """Overwrite the collected log-probabilities with the loss's own scoring of the stored
        actions, so that the PPO ratio is 1 and the KL 0 at the collecting parameters."""
        key = self.loss.tensor_keys.sample_log_prob
        batch.set_(key, self.score(batch).to(batch.get(key).dtype))

    def set_lr(self, lr: float) -> None:
        """The learning rate of the actor (and of the critic when ``train.critic_lr`` is null)."""
        self.lr = lr
        for g in self.optim.param_groups:
            g["lr"] = lr

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """GAE + epochs of minibatch PPO on one collected batch [N, T]; adapts the lr."""
        t = self.cfg.train
        batch = batch.to(self.device)
        with torch.no_grad():
            if t.rescore_actions:
                self.rescore(batch)
            self.gae(batch)
            norm = value_norm_of(self.critic)
            if norm is not None:  # the critic's targets of this batch set its scale
                norm.update(batch.get(self.loss.tensor_keys.value_target))
        flat = batch.reshape(-1)
        optims = [o for o in (self.optim, self.critic_optim) if o is not None]
        n = flat.shape[0]
        mb = min(t.minibatch_size, n)
        # the per-minibatch figures stay tensors on the device until the epoch's end (no sync per minibatch)
        logs: dict[str, list[torch.Tensor]] = {name: [] for name in LOSS_LOGS}
        imitation: list[torch.Tensor] = []
        weight = t.demos.weight(self.frames) if self.demos is not None else 0.0
        vn = vecnorm_of(self.env)
        if t.lr_schedule == "linear":
            self.set_lr(linear_lr(t, self.frames, self.wall))
        for _ in range(t.epochs):
            perm = torch.randperm(n)
            for start in range(0, n - mb + 1, mb):
                sub = flat[perm[start:start + mb]]
                out = self.loss(sub)
                total = (out["loss_objective"] + out["loss_bounds"] + out.get("loss_entropy", torch.zeros(()))
                         + out["loss_critic"])  # the actor's terms and the critic's touch disjoint parameters
                if weight > 0:
                    err = self.demos.error(self.mean_action, vn, torch.randint(len(self.demos), (t.demos.batch,)))
                    total = total + weight * err
                    imitation.append(err.detach())
                for o in optims:
                    o.zero_grad(set_to_none=True)
                total.backward()
                for params, max_norm in self.clip_groups:
                    torch.nn.utils.clip_grad_norm_(params, max_norm)
                for o in optims:
                    o.step()
                for name, key in LOSS_LOGS.items():
                    logs[name].append(out.get(key, torch.zeros(())).detach())
            kl = _mean(logs["kl"][-max(1, n // mb):])
            if t.lr_schedule == "adaptive":
                if kl > 2.0 * t.kl_target:
                    self.set_lr(max(self.lr / 1.5, t.lr_min))
                elif kl < 0.5 * t.kl_target:
                    self.set_lr(min(self.lr * 1.5, t.lr_max))
        out = {k: _mean(v) for k, v in logs.items()}
        out["imitation_weight"] = weight
        out["imitation_mse"] = _mean(imitation) if imitation else math.nan
        return out

    def periodic_eval(self, last: bool) -> dict[str, float]:
        """The ``train.eval_every`` evaluation when this iteration (or the ``last``) is due one."""
        t = self.cfg.train
        if self.evaluator is None or not (last or self.iteration % t.eval_every == 0):
            return {}
        start = time.perf_counter()
        env_device = torch.device(self.cfg.env.sim.device)  # the evaluation env's
        actor = self.actor if self.device == env_device else copy.deepcopy(self.actor).to(env_device)
        vn = vecnorm_of(self.env)
        summary = self.evaluator(actor, None if vn is None else vn.state_dict())
        row = {"eval_success": summary["success_rate"], "eval_error_m": summary["mean_error_m"],
               "eval_s": round(time.perf_counter() - start, 3)}
        print(f"eval  {self.iteration:4d}  success {row['eval_success']:.3f} on {summary['num_configs']} configs  "
              f"error {row['eval_error_m']:.3f} m  ({row['eval_s']:.1f} s)", flush=True)
        return row

    @staticmethod
    def episode_stats(batch: TensorDictBase) -> dict[str, float]:
        """Return, length, success and error of the episodes that ended in ``batch``."""
        done = batch["next", "done"].squeeze(-1)
        k = int(done.sum())
        if k == 0:
            return {"episodes": 0, "mean_return": math.nan, "mean_episode_length": math.nan,
                    "success_rate": math.nan, "mean_error_m": math.nan}
        nxt = batch["next"]
        return {
            "episodes": k,
            "mean_return": float(nxt["episode_reward"].squeeze(-1)[done].mean()),
            "mean_episode_length": float(nxt["step_count"].squeeze(-1)[done].float().mean()),
            "success_rate": float(nxt["outcome", "success"].squeeze(-1)[done].mean()),
            "mean_error_m": float(nxt["outcome", "error"].squeeze(-1)[done].mean()),
        }

    def append_progress(self, row: dict[str, float]) -> None:
        """One row per iteration in progress.csv (header on the first; a file from an older
        version with fewer columns is rewritten with the current ones)."""
        path = self.run_dir / "progress.csv"
        if path.exists() and pd.read_csv(path, nrows=0).columns.tolist() != PROGRESS_COLUMNS:
            pd.read_csv(path).reindex(columns=PROGRESS_COLUMNS).to_csv(path, index=False)
        pd.DataFrame([row], columns=PROGRESS_COLUMNS).to_csv(path, mode="a", header=not path.exists(), index=False)

    # ------------------------------------------------------------ loop

    def collector(self, total_frames: int) -> Collector:
        """A TorchRL Collector of ``num_envs x horizon`` frames per batch over this trainer's env and actor.

        The env's tensors stay on its device (``env.sim.device``), the actor runs on ``train.device``
        and the batch is stored there, so the learner gets device tensors. The MLP policy needs
        no env transforms, so the collector is told not to append any (torchrl >= 0.16 would add an
        ``InitTracker`` otherwise).
        """
        t = self.cfg.train
        return Collector(self.env, self.actor, frames_per_batch=t.num_envs * t.horizon, total_frames=total_frames,
                         device=self.env.device, storing_device=self.device, policy_device=self.device,
                         auto_register_policy_transforms=False)

    def run(self) -> None:
        """Train until ``train.total_frames``; checkpoint every ``train.checkpoint_every``."""
        t = self.cfg.train
        remaining = t.total_frames - self.frames
        if remaining <= 0:
            print(f"already trained {self.frames} frames")
            return
        if t.max_wall_time_s is not None and self.wall >= t.max_wall_time_s:
            print(f"already trained {self.wall:.0f} s (train.max_wall_time_s {t.max_wall_time_s:.0f})")
            return
        if self.demos is not None and self.frames == 0:
            start = time.perf_counter()
            self.pretrain()
            self.wall += self.demo_search_s + time.perf_counter() - start  # both count as training time
        collector = self.collector(remaining)
        bar = tqdm(total=t.total_frames, initial=self.frames, unit="frames", dynamic_ncols=True,
                   disable=not sys.stderr.isatty() and os.environ.get("NP_THROW_PROGRESS") != "1")
        t_start = time.perf_counter() - self.wall
        t_iter = time.perf_counter()
        try:
            for batch in collector:
                batch = batch.reshape(t.num_envs, -1) if batch.ndim == 1 else batch
                stats = self.episode_stats(batch)
                t_update = time.perf_counter()
                losses = self.update(batch)
                collector.update_policy_weights_()
                self.iteration += 1
                self.frames += batch.numel()
                t_eval = time.perf_counter()
                fps = batch.numel() / (t_eval - t_iter)
                split = {"collect_s": round(t_update - t_iter, 3), "update_s": round(t_eval - t_update, 3)}
                budget = t.max_wall_time_s is not None and t_eval - t_start >= t.max_wall_time_s
                evals = self.periodic_eval(last=budget or self.frames >= t.total_frames)
                now = time.perf_counter()
                self.wall = now - t_start
                t_iter = now
                std = float(self.actor.module[0].module.log_std.detach().clamp(-5.0, 2.0).exp().mean())
                row = {"iteration": self.iteration, "frames": self.frames, "wall_time_s": round(self.wall, 2),
                       "frames_per_s": round(fps, 1), **stats, **losses, "lr": self.lr, "action_std": std,
                       "curriculum_level": self.level, "reward_stage": self.reward_stage, **split, **evals}
                self.append_progress(row)
                sr = stats["success_rate"]
                if self.curriculum is not None and self.curriculum.update(sr):
                    self.apply_curriculum()
                    print(f"curriculum: level {self.curriculum.level:.2f}", flush=True)
                self.apply_reward_schedule()  # for the next batch
                score = sr if self.evaluator is None else evals.get("eval_success", math.nan)
                if self.level >= 1.0 and not math.isnan(score) and score > self.best_success:  # full distribution
                    self.best_success = score
                    self.save("best.pt")
                if self.iteration % t.checkpoint_every == 0:
                    self.save("latest.pt")
                if t.snapshot_every and self.iteration % t.snapshot_every == 0:
                    self.save(f"snapshots/iter_{self.iteration:04d}.pt")
                bar.update(batch.numel())
                bar.set_postfix(fps=f"{fps:.0f}", success=f"{sr:.3f}", ret=f"{stats['mean_return']:.1f}")
                print(f"iter {self.iteration:4d}  frames {self.frames:>10d}  {fps:7.0f} f/s  "
                      f"success {sr:.3f}  return {stats['mean_return']:8.2f}  kl {losses['kl']:.4f}  "
                      f"lr {self.lr:.2e}", flush=True)
                if t.max_wall_time_s is not None and self.wall >= t.max_wall_time_s:
                    print(f"train.max_wall_time_s reached: {self.wall:.0f} s", flush=True)
                    break
        finally:
            collector.shutdown()
            bar.close()
        self.save("latest.pt")


def write_config(trainer: Trainer) -> None:
    """Write the run's resolved ``config.yaml`` (atomically) and its ``numerics.json``."""
    run_dir = trainer.run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / f"config{TMP_SUFFIX}"
    tmp.write_text(yaml.safe_dump(to_dict(trainer.cfg), sort_keys=False))
    os.replace(tmp, run_dir / "config.yaml")
    trainer.numerics.write(run_dir / "numerics.json")


def resume_trainer(run_dir: Path, overrides: list[str] | None = None) -> Trainer:
    """A Trainer continuing the run in ``run_dir`` from ``latest.pt``, with the command line's
    overrides on top of the saved config (e.g. a larger ``train.total_frames``). Nothing on disk
    changes until the checkpoint has loaded into networks built from that config; a run killed
    before its first checkpoint starts over from its saved config."""
    cfg_path = run_dir / "config.yaml"
    if not cfg_path.is_file():
        raise FileNotFoundError(f"--resume: {run_dir} holds no run (no {cfg_path.name})")
    cfg = load_config(upgrade_config(read_yaml(cfg_path)), overrides)
    latest, best = run_dir / "latest.pt", run_dir / "best.pt"
    ck = None
    if latest.is_file():
        try:
            ck = read_checkpoint(latest, CHECKPOINT_KEYS)
        except UnreadableCheckpoint as err:
            hint = f"; {best} may be intact: copy it to {latest} to resume from it" if best.is_file() else ""
            raise UnreadableCheckpoint(f"{err}{hint}") from None
    elif best.is_file():  # a checkpoint that starting over would overwrite
        raise CheckpointError(f"--resume: {latest} is missing but {best} exists; copy it to {latest.name} to "
                              "resume from it, or choose another --run-dir to start over")
    picked = ck.get("numerics", {}).get("chosen") if ck is not None and cfg.train.matmul_dtype == "auto" else None
    if ck is not None:
        trainer = Trainer(cfg, run_dir, picked)  # an auto run keeps the numerics it picked
        trainer.load(latest, ck)
        print(f"resumed at iteration {trainer.iteration}, {trainer.frames} frames")
    else:
        print(f"{run_dir}: killed before its first checkpoint, starting over from its config.yaml")
        trainer = new_trainer(cfg, run_dir)
    for stale in run_dir.glob(f"*{TMP_SUFFIX}"):  # a write the last run did not finish
        stale.unlink()
    trim_progress(run_dir, trainer.iteration)
    write_config(trainer)
    return trainer


def new_trainer(cfg: Config, run_dir: Path) -> Trainer:
    """A trainer at iteration 0: fresh networks, or those of ``train.init_from``."""
    trainer = Trainer(cfg, run_dir)
    if cfg.train.init_from is not None:
        trainer.start_from(Path(cfg.train.init_from))
    return trainer


def trim_progress(run_dir: Path, iteration: int) -> None:
    """Drop progress rows written after the checkpoint (a run killed between the two) and a
    torn last line (a run killed while writing it)."""
    path = run_dir / "progress.csv"
    if not path.exists():
        return
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    lines = text.splitlines(keepends=True)
    if len(lines) <= 1:
        path.unlink()
        return
    path.write_text(text)
    df = pd.read_csv(path)
    df[df["iteration"] <= iteration].to_csv(path, index=False)


def start(args: argparse.Namespace) -> tuple[Path, Trainer, RunLock | None]:
    """The run dir, its trainer (a new run's config written, a resumed run's checkpoint loaded)
    and the run dir's lock, taken before anything in it changes."""
    lock = None
    try:
        if args.resume:
            if args.run_dir is None or args.config is not None:
                raise ValueError("--resume continues the config.yaml of --run-dir: give --run-dir, not --config "
                                 "(change values with section.key=value overrides)")
            run_dir = args.run_dir
            if run_dir.is_dir():  # otherwise resume_trainer says it holds no run
                check_output_dir(run_dir, "--run-dir")
                lock = take_lock(run_dir)
            trainer = resume_trainer(run_dir, args.overrides)
        else:
            cfg = load_config(args.config, args.overrides)
            run_dir = args.run_dir or Path("runs") / (Path(args.config).stem if args.config else "paper")
            check_output_dir(run_dir, "--run-dir")
            run_dir.mkdir(parents=True, exist_ok=True)
            lock = take_lock(run_dir)  # two new runs started at once: one of them trains
            if (run_dir / "config.yaml").exists() or (run_dir / "progress.csv").exists():
                raise ValueError(f"{run_dir} already holds a run: pass --resume or choose another --run-dir")
            trainer = new_trainer(cfg, run_dir)
            write_config(trainer)
    except BaseException:
        if lock is not None:
            lock.release()
        raise
    return run_dir, trainer, lock


def take_lock(run_dir: Path) -> RunLock:
    """``run_dir``'s lock (RunDirBusy, a ValueError, naming the pid that holds it); says so when
    it takes over the lock of a killed run."""
    lock = RunLock(run_dir).acquire()
    if (note := lock.takeover_note()) is not None:
        print(note, flush=True)
    return lock


def main(argv: list[str] | None = None) -> None:
    """Parse the command line and train. Expected failures are one ``error:`` line and exit 2;
    Ctrl-C is one ``interrupted`` line and exit 130 (the run resumes from its last checkpoint)."""
    p = argparse.ArgumentParser(prog="python -m np_throw.train",
                                description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help="YAML with env: and train: sections, or a shipped config's name")
    p.add_argument("--run-dir", type=Path, default=None,
                   help="default runs/<config name>; one training process at a time (<run_dir>/train.lock)")
    p.add_argument("--resume", action="store_true", help="continue from <run_dir>/latest.pt")
    p.add_argument("overrides", nargs="*", help="section.key=value, e.g. train.lr=3e-4 env.sim.timestep=0.002")
    args = p.parse_intermixed_args(argv)  # overrides before, between or after the options
    if argv is None and not all(k in os.environ for k in MALLOC_ENV):
        os.environ.update(MALLOC_ENV)
        os.execv(sys.executable, [sys.executable, "-m", "np_throw.train", *sys.argv[1:]])
    run_dir, lock = None, None
    try:
        try:
            run_dir, trainer, lock = start(args)
        except EXPECTED_ERRORS as err:  # bad config, checkpoint, file, busy run dir, disk or permissions
            fail(err)
        try:
            trainer.run()
        except OSError as err:  # disk or permissions mid-run; anything else is a bug and keeps its traceback
            fail(err)
    except KeyboardInterrupt:  # no checkpoint of a half-done iteration: the last complete one stays
        hint = "" if lock is None else (f": python -m np_throw.train --run-dir {run_dir} --resume continues from "
                                        "its last checkpoint")
        print(f"interrupted{hint}", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    finally:
        if lock is not None:
            lock.release()
    print(f"done: {trainer.frames} frames in {trainer.wall:.0f} s; best success {trainer.best_success:.3f}; "
          f"checkpoints in {run_dir}")


if __name__ == "__main__":
    main()
