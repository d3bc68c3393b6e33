"""A curriculum over the configuration distribution: start on an easy sub-distribution and
widen every sampling range towards the full one as the training success rises.

At level 0 the env samples from the start config's ranges (e.g. ``configs/easy.yaml``: one
object, near targets); at level 1 from the run's own (Table I). Each range is interpolated
linearly: low = low_start + level (low_full - low_start), the same for high. After an
iteration whose training success reaches ``train.curriculum_threshold`` the level rises by
``train.curriculum_step``. The trainer hands the ranges to the env (``ThrowEnv.set_ranges``).
"""

from __future__ import annotations

from np_throw.config import ConfigError
from np_throw.envs.config import EnvConfig, load_env_config
from np_throw.envs.sampling import SAMPLING_RANGES, range_of


class Curriculum:
    """The sampling ranges between a start config and the full ranges of ``full``, by level."""

    def __init__(self, full: EnvConfig, start: str, threshold: float, step: float, level: float = 0.0):
        self.full = full
        self.start = load_env_config(start)
        for name in SAMPLING_RANGES:
            if len(range_of(self.start, name)) != len(range_of(self.full, name)):
                raise ConfigError(f"train.curriculum: {name} of {start} has another length than the run's")
        self.threshold, self.step = threshold, step
        self.level = level

    def ranges(self) -> dict[str, list[float]]:
        """The sampling ranges of the current level, by ``section.field`` name."""
        a = self.level
        out = {}
        for name in SAMPLING_RANGES:
            lo, hi = range_of(self.start, name), range_of(self.full, name)
            out[name] = list(hi) if a >= 1.0 else [s + a * (f - s) for s, f in zip(lo, hi, strict=True)]
        return out

    def update(self, success: float) -> bool:
        """Widen after a successful iteration; True when the level changed."""
        if self.level >= 1.0 or not success >= self.threshold:
            return False
        self.level = min(1.0, round(self.level + self.step, 6))
        return True
