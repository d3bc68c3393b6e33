"""Reset distribution (paper Table I): object model, its observed estimate, target, joints."""

from __future__ import annotations

import torch

from np_throw.config import EnvConfig

OBJECT_FIELDS = ("mass", "width", "height", "mu_s", "mu_k")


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
