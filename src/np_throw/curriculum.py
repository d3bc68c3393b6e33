"""A curriculum over the configuration distribution: start on an easy sub-distribution and
widen every sampling range towards the full one as the training success rises.

At level 0 the env samples from the start config's ranges (e.g. ``configs/easy.yaml``: one
object, near targets); at level 1 from the run's own (Table I). Each range is interpolated
linearly: low = low_start + level (low_full - low_start), the same for high. After an
iteration whose training success reaches ``train.curriculum_threshold`` the level rises by
``train.curriculum_step``.
"""

from __future__ import annotations

import copy

from np_throw.config import ConfigError, EnvConfig, load_env_config

RANGES = (("object", "width"), ("object", "height"), ("object", "mass"), ("object", "mu_s"),
          ("object", "mu_k"), ("target", "r"), ("target", "z"), ("init", "center"), ("init", "half_range"))


class Curriculum:
    """Interpolates the sampling ranges of ``target`` (the env's live config) between a start
    config and the full ranges."""

    def __init__(self, target: EnvConfig, start: str, threshold: float, step: float, level: float = 0.0):
        self.target = target
        self.full = copy.deepcopy(target)
        self.start = load_env_config(start)
        for section, name in RANGES:
            if len(getattr(getattr(self.start, section), name)) != len(getattr(getattr(self.full, section), name)):
                raise ConfigError(f"train.curriculum: {section}.{name} of {start} has another length than the run's")
        self.threshold, self.step = threshold, step
        self.level = level
        self.apply()

    def apply(self) -> None:
        """Write the ranges of the current level into the env's config."""
        a = self.level
        for section, name in RANGES:
            lo = getattr(getattr(self.start, section), name)
            hi = getattr(getattr(self.full, section), name)
            vals = list(hi) if a >= 1.0 else [s + a * (f - s) for s, f in zip(lo, hi, strict=True)]
            setattr(getattr(self.target, section), name, vals)

    def update(self, success: float) -> bool:
        """Widen after a successful iteration; True when the level changed."""
        if self.level >= 1.0 or not success >= self.threshold:
            return False
        self.level = min(1.0, round(self.level + self.step, 6))
        self.apply()
        return True
