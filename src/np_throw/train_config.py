"""The training run's configuration: PPO settings (``train:``), the reward schedule, and the
run config (``env:`` + ``train:``) that ``python -m np_throw.train`` reads and saves beside a run.

The dataclass defaults are the paper's settings; units are SI.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from np_throw.config import (
    check,
    check_finite,
    check_sections,
    from_dict,
    read_yaml,
    section_data,
    to_dict,
    with_overrides,
)
from np_throw.envs.config import EnvConfig, RewardConfig, load_env_config
from np_throw.modules import ACTION_DISTS, MATMUL_DTYPES


@dataclass
class RewardStage:
    """A change of reward weights during training: from ``frames`` trained frames on, the
    fields in ``set`` replace those of ``env.reward`` (stages apply in order, each on top of
    the earlier ones)."""

    frames: int = 0  # trained frames at which the stage starts
    set: dict[str, Any] = field(default_factory=dict)  # RewardConfig fields, e.g. {live_thrown: 0.0}

    def validate(self, name: str = "train.reward_schedule") -> RewardStage:
        """Raise ConfigError on a negative frame count or an unknown / ill-typed reward field."""
        check(int(self.frames) >= 0, f"{name}.frames", f"must be >= 0, got {self.frames}")
        check(isinstance(self.set, dict) and bool(self.set), f"{name}.set",
               f"must be a non-empty mapping of env.reward fields, got {self.set!r}")
        from_dict(RewardConfig, dict(self.set), f"{name}.set.").validate()  # unknown keys / bad types raise
        return self


def staged_reward(base: RewardConfig, schedule: list[RewardStage], frames: int) -> tuple[RewardConfig, int]:
    """The reward config in force after ``frames`` trained frames, and how many stages apply."""
    data, k = to_dict(base), 0
    for stage in schedule:
        if frames >= stage.frames:
            data.update(stage.set)
            k += 1
    return from_dict(RewardConfig, data, "env.reward.").validate(), k


@dataclass
class DemoConfig:
    """Demonstrations (np_throw.demos): open-loop throws searched for sampled configurations at the
    start of a run, cloned into the actor before the first batch, then imitated alongside PPO
    with a weight that decays to zero. The search's time counts as training time."""

    configs: int = 0  # configurations to search (drawn from the env's ranges); 0 and no file: off
    file: str | None = None  # a find_throw --configs CSV to use instead of searching
    segments: int = 12  # profile segments of 3 policy steps each (then the braking law)
    pop: int = 32  # candidate profiles per configuration and generation
    iters: int = 6  # generations
    warm_pop: int = 512  # > 0: every search starts from one far throw searched first with this population
    warm_iters: int = 12  # ... and this many generations
    warm_std: float = 0.3  # ... and the per-configuration searches' std around it
    max_error: float | None = 0.3  # imitate the solved throws and those within this of the target (m);
    # null: only the solved ones
    pretrain_steps: int = 300  # full-batch Adam steps of behaviour cloning before the first batch
    pretrain_lr: float = 1e-3
    coef: float = 1.0  # weight of the imitation loss (mean squared action error) in each minibatch
    decay_frames: int = 5_000_000  # ... falling linearly to 0 over this many trained frames
    batch: int = 4096  # demonstration steps per minibatch

    @property
    def enabled(self) -> bool:
        """Whether the run uses demonstrations."""
        return self.configs > 0 or self.file is not None

    def validate(self) -> DemoConfig:
        """Raise ConfigError naming the first bad field; return self."""
        for name in ("configs", "pretrain_steps", "warm_pop"):
            check(getattr(self, name) >= 0, f"train.demos.{name}", f"must be >= 0, got {getattr(self, name)}")
        for name in ("segments", "pop", "iters", "warm_iters", "decay_frames", "batch"):
            check(getattr(self, name) >= 1, f"train.demos.{name}", f"must be >= 1, got {getattr(self, name)}")
        check(self.coef >= 0, "train.demos.coef", f"must be >= 0, got {self.coef}")
        check(self.pretrain_lr > 0, "train.demos.pretrain_lr", f"must be > 0, got {self.pretrain_lr}")
        check(self.max_error is None or self.max_error > 0, "train.demos.max_error",
              f"must be > 0 or null, got {self.max_error}")
        check(self.warm_std > 0, "train.demos.warm_std", f"must be > 0, got {self.warm_std}")
        return self

    def weight(self, frames: int) -> float:
        """The imitation loss's weight after ``frames`` trained frames."""
        return self.coef * max(0.0, 1.0 - frames / self.decay_frames)


@dataclass
class TrainConfig:
    """PPO settings; the defaults are the paper's (its rl-games PPO)."""

    num_envs: int = 4096  # parallel simulations
    horizon: int = 64  # steps per env per iteration (frames per batch = num_envs * horizon)
    total_frames: int = 262_144_000  # env steps to train for (the paper: 1000 batches of 4096 x 64)
    max_wall_time_s: float | None = None  # also stop after the iteration that reaches this much
    # training time (wall_time_s in progress.csv, kept across --resume); None: frames only
    actor_hidden: list[int] = field(default_factory=lambda: [1024, 512, 256, 128, 64])  # GELU MLP widths
    critic_hidden: list[int] = field(default_factory=lambda: [1024, 512, 256, 128, 64])
    init_log_std: float = 0.0  # state-independent log std of the Gaussian
    action_dist: str = "normal"  # normal: a Gaussian with an unbounded mean, its sample clipped to
    # [-1, 1] by the env, means beyond +-bounds_soft penalized (the authors' rl_games policy);
    # tanh_normal: the Gaussian squashed by tanh (the policies before this option)
    bounds_coef: float = 0.001  # normal: weight of sum_j relu(|mean_j| - bounds_soft)^2 in the loss
    bounds_soft: float = 1.1  # normal: the soft bound on the mean
    lr: float = 1e-3  # Adam learning rate (start)
    lr_schedule: str = "adaptive"  # adaptive (KL-driven, as rl-games) | fixed | linear (from lr down to
    # lr_end over the budget: total_frames or max_wall_time_s, whichever is nearer its end)
    lr_end: float = 1e-4  # linear: the rate at the budget's end
    kl_target: float = 0.008  # adaptive schedule: lr / 1.5 above 2x, x 1.5 below 0.5x
    rescore_actions: bool = False  # score the collected actions as the loss does before updating.
    # With tanh_normal the collector scores the exact pre-tanh sample, the loss the one rebuilt from
    # the rounded action; once tanh saturates these differ (a KL of ~0.01 with no update). With
    # normal both score the same stored action
    lr_min: float = 1e-6
    lr_max: float = 1e-2
    epochs: int = 5  # passes over each batch
    minibatch_size: int = 16384
    clip: float = 0.2  # PPO ratio clip
    critic_coef: float = 2.0
    critic_lr: float | None = 1e-3  # the critic's own Adam learning rate (fixed; the actor's follows
    # the KL); None: one optimizer for both at the actor's rate (the policies before this option)
    critic_max_grad_norm: float = 1.0  # the critic's own gradient clip (with critic_lr)
    value_norm: bool = True  # the critic learns returns normalized by their running mean and std
    # (updated each iteration); its output, for GAE, is in return units
    reward_scale: float = 1.0  # the env's rewards x this before GAE and the critic (a TorchRL
    # RewardScaling transform; progress.csv still logs the unscaled returns)
    entropy_coef: float = 0.0
    gamma: float = 0.995
    lmbda: float = 0.95
    max_grad_norm: float = 1.0
    normalize_advantage: bool = True
    seed: int = 0
    device: str = "cpu"  # torch device for the networks (cuda when present and asked)
    matmul_dtype: str = "auto"  # auto | float32 | bfloat16: the networks' inner layers in bfloat16, or
    # the faster of the two on this machine (auto: a start-up probe, np_throw.numerics)
    # (autocast; first and last layers stay float32): a 1.4x faster PPO update on this machine
    # kind's AMX CPU (python -m np_throw.tools.bench_update); saved with the run, so evaluation uses the same numerics
    checkpoint_every: int = 1  # iterations between checkpoints
    snapshot_every: int = 0  # also keep a copy of the checkpoint every this many iterations as
    # <run_dir>/snapshots/iter_NNNN.pt (to evaluate or study the policy as it was then); 0: off
    eval_every: int = 0  # iterations between deterministic evaluations on a fixed set of
    # configurations (and one after the last iteration); best.pt is then the best evaluated policy,
    # otherwise the best single-batch training success. 0: off. Counts as training time.
    eval_configs: int = 1024  # size of that set (sampled once, kept in <run_dir>/eval_configs.csv)
    eval_seed: int = 1_000_000  # its sampling seed (apart from the training seeds)
    eval_timestep: float | None = None  # physics step for those evaluations; None: env.sim.timestep
    curriculum: str | None = None  # env YAML of an easy start distribution (e.g. configs/easy.yaml):
    # the sampling ranges widen from it to the env's own (np_throw.curriculum); None: no curriculum
    curriculum_threshold: float = 0.8  # widen after an iteration with at least this training success
    curriculum_step: float = 0.1  # fraction of the way to the full ranges per widening
    target_focus: float = 0.0  # share of the training resets whose target comes from the (r, z) bins
    # weighted by their recent failure rate (np_throw.envs.target_focus); 0: uniform (the paper)
    target_focus_bins: list[int] = field(default_factory=lambda: [4, 4])  # bins over target.r, target.z
    target_focus_window: int = 512  # episodes per bin its running success rate spans
    reward_schedule: list[RewardStage] = field(default_factory=list)  # reward weights by trained
    # frames (e.g. the live term off once the policy throws); [] keeps env.reward throughout
    demos: DemoConfig = field(default_factory=DemoConfig)  # demonstrations to start from (off by default)
    init_from: str | None = None  # a checkpoint whose networks, observation statistics and learning
    # rate start this run (fine-tuning, e.g. with friction noise); Adam and the counters start afresh

    def validate(self) -> TrainConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check_finite(self, "train")
        for name in ("num_envs", "horizon", "total_frames", "epochs", "minibatch_size", "checkpoint_every"):
            check(int(getattr(self, name)) >= 1, f"train.{name}", f"must be >= 1, got {getattr(self, name)}")
        for name in ("lr", "kl_target", "clip", "lr_min", "lr_max", "lr_end", "reward_scale"):
            check(getattr(self, name) > 0, f"train.{name}", f"must be > 0, got {getattr(self, name)}")
        for name in ("eval_every", "snapshot_every"):
            check(getattr(self, name) >= 0, f"train.{name}", f"must be >= 0 (0: off), got {getattr(self, name)}")
        check(self.eval_configs >= 1, "train.eval_configs", f"must be >= 1, got {self.eval_configs}")
        check(self.eval_timestep is None or self.eval_timestep > 0, "train.eval_timestep",
               f"must be > 0 or null, got {self.eval_timestep}")
        check(self.max_wall_time_s is None or self.max_wall_time_s > 0, "train.max_wall_time_s",
               f"must be > 0 or null, got {self.max_wall_time_s}")
        check(0 < self.gamma <= 1 and 0 < self.lmbda <= 1, "train.gamma", "gamma and lmbda must be in (0, 1]")
        check(self.action_dist in ACTION_DISTS, "train.action_dist",
              f"must be one of {list(ACTION_DISTS)}, got {self.action_dist!r}")
        check(self.bounds_coef >= 0 and self.bounds_soft > 0, "train.bounds_coef",
              f"bounds_coef must be >= 0 and bounds_soft > 0, got {self.bounds_coef}, {self.bounds_soft}")
        check(self.critic_lr is None or self.critic_lr > 0, "train.critic_lr",
              f"must be > 0 or null, got {self.critic_lr}")
        check(self.critic_max_grad_norm > 0, "train.critic_max_grad_norm",
              f"must be > 0, got {self.critic_max_grad_norm}")
        check(self.lr_schedule in ("adaptive", "fixed", "linear"), "train.lr_schedule",
               f"must be adaptive, fixed or linear, got {self.lr_schedule!r}")
        check(self.lr_schedule != "linear" or self.lr_min <= self.lr_end <= self.lr, "train.lr_end",
              f"must be within [lr_min, lr] = [{self.lr_min}, {self.lr}], got {self.lr_end}")
        check(all(int(h) >= 1 for h in self.actor_hidden + self.critic_hidden), "train.actor_hidden",
               "layer widths must be >= 1")
        check(0.0 <= self.target_focus <= 1.0, "train.target_focus", f"must be in [0, 1], got {self.target_focus}")
        check(len(self.target_focus_bins) == 2 and min(self.target_focus_bins) >= 1 and self.target_focus_window >= 1,
              "train.target_focus_bins", "must be [n_r, n_z] >= 1, with target_focus_window >= 1")
        check(not (self.target_focus > 0 and self.curriculum), "train.target_focus",
              "cannot be combined with train.curriculum (its bins span the full target ranges)")
        check(0 < self.curriculum_step <= 1, "train.curriculum_step", f"must be in (0, 1], got {self.curriculum_step}")
        check(self.matmul_dtype in ("auto", *MATMUL_DTYPES), "train.matmul_dtype",
              f"must be auto, float32 or bfloat16, got {self.matmul_dtype!r}")
        check(self.device == "cpu" or self.device.startswith("cuda"), "train.device",
               f"must be cpu or cuda[:i], got {self.device!r}")
        for i, stage in enumerate(self.reward_schedule):
            stage.validate(f"train.reward_schedule[{i}]")
        frames = [int(s.frames) for s in self.reward_schedule]
        check(frames == sorted(frames), "train.reward_schedule", f"stages must be in frame order, got {frames}")
        check(0 < self.clip <= 1, "train.clip", f"must be in (0, 1], got {self.clip}")
        for name in ("max_grad_norm", "critic_coef"):
            check(getattr(self, name) > 0, f"train.{name}", f"must be > 0, got {getattr(self, name)}")
        check(self.entropy_coef >= 0, "train.entropy_coef", f"must be >= 0, got {self.entropy_coef}")
        check(self.lr_min <= self.lr <= self.lr_max, "train.lr",
              f"must be within [lr_min, lr_max] = [{self.lr_min}, {self.lr_max}], got {self.lr}")
        self.demos.validate()
        check(self.curriculum_threshold <= 1, "train.curriculum_threshold",
              f"must be <= 1 (a success rate), got {self.curriculum_threshold}")
        return self


@dataclass
class Config:
    """A training run: the environment and the trainer."""

    env: EnvConfig = field(default_factory=EnvConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def validate(self) -> Config:
        """Validate all sections."""
        self.env.validate()
        self.train.validate()
        return self


def config_from_dict(data: dict[str, Any]) -> Config:
    """A run config from a whole-config dict (a checkpoint's or a YAML file's); the sections of
    other owners (``sysid``, ``plan``, ``deploy``) are theirs and left out."""
    return Config(env=load_env_config(data), train=from_dict(TrainConfig, section_data(data, "train"), "train.")
                  ).validate()


def load_config(path: str | Path | dict[str, Any] | None = None, overrides: list[str] | None = None) -> Config:
    """A run config from a YAML file's ``env:`` and ``train:`` sections (or a dict of them; None:
    the defaults, the paper's); overrides are ``section.key=value`` strings, e.g. ``train.lr=3e-4``."""
    check_sections(overrides, ("env", "train"), "a training run")
    data = {} if path is None else path if isinstance(path, dict) else read_yaml(path)
    cfg = config_from_dict(data)
    return Config(env=load_env_config(cfg.env, overrides), train=with_overrides(cfg.train, "train", overrides))
