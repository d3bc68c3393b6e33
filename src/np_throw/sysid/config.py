"""System identification's configuration (``sysid:``) and the config its commands read:
the arm and object model of ``env:`` with the ``sysid:`` settings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from np_throw.config import (
    SECTIONS,
    check,
    check_finite,
    check_range,
    check_sections,
    from_dict,
    range_field,
    read_yaml,
    section_data,
    to_dict,
    with_overrides,
)
from np_throw.envs.config import EnvConfig, load_env_config


@dataclass
class ExciteConfig:
    """Minimum-jerk cyclic excitation trajectories (``python -m np_throw.sysid excite``)."""

    num_trajectories: int = 13
    duration: float = 3.2  # s per trajectory
    rate: float = 500.0  # Hz, the command stream sent to the robot
    amplitude: list[float] = range_field(0.1, 0.7)  # rad, swing of one segment away from the centre
    segment_time: list[float] = range_field(0.15, 1.0)  # s, one rest-to-rest segment (half a cycle)
    centre_spread: float = 0.25  # rad, each joint's centre = home + U(-spread, spread)
    limit_fraction: float = 0.9  # segments are slowed to stay within this fraction of the
    # robot's velocity / acceleration limits and of jerk_limit
    jerk_limit: float = 1000.0  # rad/s^3; higher than the policy's 150 so identification also
    # covers the accelerations of a throw
    seed: int = 0


@dataclass
class SyntheticConfig:
    """How ``excite --simulate`` turns command streams into "measured" hardware-layout logs."""

    log_rate: float = 20.0  # Hz
    jitter: float = 0.003  # s, uniform timestamp jitter
    noise_q: float = 5e-5  # rad, Gaussian position noise
    noise_qd: float = 1e-3  # rad/s, Gaussian velocity noise
    seed: int = 0


@dataclass
class LearnedConfig:
    """The learned actuator model, diagnose's fix of last resort (``np_throw.sysid.learned``)."""

    enabled: bool = True  # trained when the sparse regression finds structure that no effect explained
    period: float = 0.01  # s, how often the network is evaluated (its output held in between)
    hidden: list[int] = field(default_factory=lambda: [32, 32])  # tanh layers
    window: float = 1.0  # s, training unrolls the network over overlapping windows this long
    iterations: int = 300  # full-batch Adam steps on the training logs (cosine learning rate)
    lr: float = 1e-2
    weight_decay: float = 1e-4
    seed: int = 0


@dataclass
class QualityConfig:
    """The quality check of measured logs before any fit (``np_throw.sysid.quality``; the
    figures in comments: the 13 real UR5e logs of docs/sysid.md)."""

    glitch: float = 0.05  # rad: a sample whose measured position steps off the path of its measured
    # velocities by more, into it and out of it, is a glitch (real logs: <= 0.011)
    gap_factor: float = 2.5  # a sampling step longer than this x the median one is a gap (dropped samples)
    max_gap: float = 0.25  # s: a gap up to this long is bridged; a longer one cuts the log
    freeze_q: float = 1e-3  # rad: a measured joint that stays this close is frozen ...
    freeze_qd: float = 0.01  # rad/s: ... with its measured velocity below this
    stop_time: float = 0.2  # s: every joint frozen this long while ...
    move_q: float = 0.02  # rad: ... the command moves this much is a protective or emergency stop
    stop_margin: float = 0.1  # s: a stopped log is cut this long before the freeze (the robot brakes into it)
    min_range: float = 0.1  # rad: a joint commanded over this must move (and follow its command)
    max_dropped: float = 0.2  # a log with a larger fraction of its rows dropped is refused
    min_duration: float = 0.5  # s: a log with less left is refused
    offset_search: float = 0.3  # s: the command-to-measurement offset is searched within +-this
    max_offset: float = 0.04  # s: a log whose offset differs from the set's median by more is realigned
    # (real logs: all within 0.01 s of the median)
    swap_margin: float = 0.1  # rad: a joint nearer (RMS) to another joint's command than to its own by more
    # is a swapped column (real logs: <= 0.007; synthetic logs with the library's effects at their test
    # ranges' ends: <= 0.014; any swap of two moving joints of the real logs: >= 0.44)
    correlation: float = 0.5  # a joint commanded over min_range must correlate with its command this much
    # (a sign flip, another log's data; real logs: >= 0.997; synthetic with large effects: >= 0.66)

    def validate(self) -> QualityConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check_finite(self, "sysid.quality")
        for name in ("glitch", "max_gap", "freeze_q", "freeze_qd", "stop_time", "move_q", "min_range",
                     "min_duration", "offset_search", "max_offset", "swap_margin"):
            check(getattr(self, name) > 0, f"sysid.quality.{name}", f"must be > 0, got {getattr(self, name)}")
        check(self.gap_factor > 1, "sysid.quality.gap_factor", f"must be > 1, got {self.gap_factor}")
        check(self.stop_margin >= 0, "sysid.quality.stop_margin", f"must be >= 0, got {self.stop_margin}")
        check(0 <= self.max_dropped < 1, "sysid.quality.max_dropped", f"must be in [0, 1), got {self.max_dropped}")
        check(-1 <= self.correlation <= 1, "sysid.quality.correlation", f"must be in [-1, 1], got {self.correlation}")
        return self


@dataclass
class SysidConfig:
    """Identification and diagnosis settings (``python -m np_throw.sysid``)."""

    pos_scale: float = 1e-3  # rad; residuals are (sim - measured) / scale, position and velocity
    vel_scale: float = 1e-2  # rad/s
    holdout: float = 0.3  # fraction of trajectories held out for scoring (at least one)
    min_improvement: float = 0.1  # a candidate must shrink the held-out gap by this fraction
    bic_threshold: float = 10.0  # ... and lower the BIC of the training fit by this much
    occam_margin: float = 0.02  # of the significant candidates whose held-out gap is within this
    # fraction of the best one's, the one with the lowest BIC is named (fewer parameters win ties)
    max_rounds: int = 3  # effects stack: each round runs on the model augmented so far
    screen: float = 0.25  # later rounds fit each candidate with the found effects fixed first, and
    # refit it jointly with them only when that shrinks the held-out gap by screen x min_improvement
    scan_points: int = 9  # coarse scan of each candidate before the least-squares refinement
    throw_scan_points: int = 33  # the same for diagnose-throws (crossing points respond to the
    # object parameters unevenly: tumbling, slip onset), a denser scan finds the right basin
    max_iter: int = 25  # least-squares iterations
    workers: int = 2  # diagnose: the candidates of a round are fitted in this many threads side by side
    # (one's numpy and Python run while another's rollouts do; the results do not depend on it)
    window: float = 0.4  # s, time windows of the "where" report
    gain_samples: int = 128  # fit: random (stiffness, damping) sets tried in parallel
    gain_factor: float = 3.0  # fit: search stiffness and damping within [1/f, f] x the start
    folds: int = 5  # the named effects are checked on this many folds by trajectory (folds.py); 0: not checked
    fold_contenders: int = 1  # ... against this many of each round's strongest other candidates
    fold_max_iter: int = 10  # least-squares iterations of a fold's refit (it starts at the named values) ...
    fold_rel_tol: float = 1e-3  # ... which stops once an iteration gains less than this fraction
    fold_learned: bool = False  # also train the learned actuator model per fold (on the fold's training
    # logs, over its refitted effects) and score the whole fix on the fold: 5 trainings more
    seed: int = 0
    excite: ExciteConfig = field(default_factory=ExciteConfig)
    synthetic: SyntheticConfig = field(default_factory=SyntheticConfig)
    learned: LearnedConfig = field(default_factory=LearnedConfig)
    quality: QualityConfig = field(default_factory=QualityConfig)

    def validate(self) -> SysidConfig:
        """Raise ConfigError naming the first bad field; return self."""
        check_finite(self, "sysid")
        for name in ("pos_scale", "vel_scale", "window", "gain_factor"):
            check(getattr(self, name) > 0, f"sysid.{name}", f"must be > 0, got {getattr(self, name)}")
        check(0 < self.holdout < 1, "sysid.holdout", f"must be in (0, 1), got {self.holdout}")
        check(self.gain_factor > 1, "sysid.gain_factor", f"must be > 1, got {self.gain_factor}")
        check(self.folds == 0 or self.folds >= 2, "sysid.folds", f"must be 0 (off) or >= 2, got {self.folds}")
        check(self.fold_contenders >= 0, "sysid.fold_contenders", f"must be >= 0, got {self.fold_contenders}")
        check(self.fold_max_iter >= 1 and 0 < self.fold_rel_tol < 1, "sysid.fold_max_iter",
              "fold_max_iter must be >= 1 and fold_rel_tol in (0, 1)")
        check(0 <= self.screen <= 1, "sysid.screen", f"must be in [0, 1], got {self.screen}")
        for name in ("max_rounds", "scan_points", "throw_scan_points", "max_iter", "gain_samples", "workers"):
            check(int(getattr(self, name)) >= 1, f"sysid.{name}", "must be >= 1")
        e = self.excite
        check(e.num_trajectories >= 1 and e.duration > 0 and e.rate > 0, "sysid.excite",
               "num_trajectories, duration and rate must be positive")
        check_range(e, "sysid.excite", "amplitude", lo=0.0)
        check_range(e, "sysid.excite", "segment_time", lo=1e-3)
        check(0 < e.limit_fraction <= 1, "sysid.excite.limit_fraction", "must be in (0, 1]")
        y = self.synthetic
        check(y.log_rate > 0 and y.jitter >= 0 and y.noise_q >= 0 and y.noise_qd >= 0, "sysid.synthetic",
               "log_rate must be > 0; jitter and noise >= 0")
        check(y.jitter < 0.5 / y.log_rate, "sysid.synthetic.jitter", "must be below half the log period")
        n = self.learned
        check(n.period > 0 and n.window > 0 and n.iterations >= 1 and n.lr > 0 and n.weight_decay >= 0,
              "sysid.learned", "period, window and lr must be > 0, iterations >= 1, weight_decay >= 0")
        check(len(n.hidden) >= 1 and all(int(h) >= 1 for h in n.hidden), "sysid.learned.hidden",
              f"needs at least one layer width >= 1, got {n.hidden}")
        self.quality.validate()
        return self


@dataclass
class SysidRun:
    """What a ``python -m np_throw.sysid`` command works with: the model (``env``), the
    identification settings (``sysid``) and the config file's other sections, kept unread so
    that the model files it writes (``model.yaml``) train and plan as the file did."""

    env: EnvConfig = field(default_factory=EnvConfig)
    sysid: SysidConfig = field(default_factory=SysidConfig)
    others: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> SysidRun:
        """Validate the env and sysid sections."""
        self.env.validate()
        self.sysid.validate()
        return self

    def to_dict(self) -> dict[str, Any]:
        """The whole config as a dict, in the section order of a config file."""
        data = {**self.others, "env": to_dict(self.env), "sysid": to_dict(self.sysid)}
        return {k: data[k] for k in SECTIONS if k in data}


def load_sysid_run(path: str | Path | None = None, overrides: list[str] | None = None) -> SysidRun:
    """The ``env:`` and ``sysid:`` sections of a YAML file (None: the defaults) with ``env.*`` and
    ``sysid.*`` overrides."""
    check_sections(overrides, ("env", "sysid"), "system identification")
    data = {} if path is None else read_yaml(path)
    sysid = from_dict(SysidConfig, section_data(data, "sysid"), "sysid.")
    others = {k: v for k, v in data.items() if k not in ("env", "sysid")}
    return SysidRun(env=load_env_config(data, overrides), sysid=with_overrides(sysid, "sysid", overrides),
                    others=others).validate()
