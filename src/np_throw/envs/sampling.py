"""Reset distribution (paper Table I): object model, its observed estimate, target, joints."""

from __future__ import annotations

import copy

import torch

from np_throw.envs.config import OBJECT_FIELDS, EnvConfig

# the config fields the reset distribution draws from, by section.field name
SAMPLING_RANGES = ("object.width", "object.height", "object.mass", "object.mu_s", "object.mu_k", "target.r",
                   "target.z", "init.center", "init.half_range")


def uniform(lo_hi: list[float], n: int, gen: torch.Generator, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """n draws from U(lo, hi)."""
    lo, hi = float(lo_hi[0]), float(lo_hi[1])
    return lo + (hi - lo) * torch.rand(n, generator=gen, dtype=dtype)


def sample_objects(cfg: EnvConfig, n: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
    """True object models: each field [n] from its configured range."""
    o = cfg.object
    return {f: uniform(getattr(o, f), n, gen) for f in OBJECT_FIELDS}


def estimate_objects(cfg: EnvConfig, true: dict[str, torch.Tensor], gen: torch.Generator) -> dict[str, torch.Tensor]:
    """The estimate the policy observes: true + U(-nu, nu) per field, kept positive."""
    out = {}
    for f in OBJECT_FIELDS:
        nu = float(cfg.object.estimate_noise.get(f, 0.0))
        x = true[f]
        if nu > 0:
            x = x + nu * (2 * torch.rand(x.shape, generator=gen, dtype=x.dtype) - 1)
            x = x.clamp_min(1e-3)
        out[f] = x
    return out


def sample_targets(cfg: EnvConfig, n: int, gen: torch.Generator) -> torch.Tensor:
    """Targets [n, 2]: horizontal distance r and elevation z (m)."""
    return torch.stack([uniform(cfg.target.r, n, gen), uniform(cfg.target.z, n, gen)], dim=-1)


def sample_joints(cfg: EnvConfig, n: int, gen: torch.Generator) -> torch.Tensor:
    """Initial planar joints [n, 3] with a level tray: q2 = -(q1 + q3)."""
    c, hr = cfg.init.center, cfg.init.half_range
    q1 = uniform([c[0] - hr[0], c[0] + hr[0]], n, gen)
    q3 = uniform([c[1] - hr[1], c[1] + hr[1]], n, gen)
    return torch.stack([q1, -(q1 + q3), q3], dim=-1)


def sample_configs(cfg: EnvConfig, n: int, gen: torch.Generator
                   ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
    """n reset configurations in ThrowEnv's draw order: (true objects, their estimates,
    targets [n, 2], joints [n, 3])."""
    true = sample_objects(cfg, n, gen)
    est = estimate_objects(cfg, true, gen)
    return true, est, sample_targets(cfg, n, gen), sample_joints(cfg, n, gen)


def range_of(cfg: EnvConfig, name: str) -> list[float]:
    """The sampling range ``name`` (one of ``SAMPLING_RANGES``) of ``cfg``."""
    section, field = name.split(".")
    return list(getattr(getattr(cfg, section), field))


def with_ranges(cfg: EnvConfig, ranges: dict[str, list[float]]) -> EnvConfig:
    """A validated copy of ``cfg`` with the sampling ranges given by name replaced."""
    unknown = set(ranges) - set(SAMPLING_RANGES)
    if unknown:
        raise ValueError(f"unknown sampling ranges {sorted(unknown)} (known: {list(SAMPLING_RANGES)})")
    out = copy.deepcopy(cfg)
    for name, values in ranges.items():
        if len(values) != len(range_of(cfg, name)):
            raise ValueError(f"{name}: expected {len(range_of(cfg, name))} values, got {values}")
        section, field = name.split(".")
        setattr(getattr(out, section), field, [float(v) for v in values])
    return out.validate()
