"""Failure-weighted target sampling for training: more of the throws where the policy misses.

The target ranges (``env.target.r`` x ``env.target.z``) are cut into a grid of bins. Each bin
keeps a running success rate of the training episodes that ended with their target in it. A
share of the resets draws its target from a bin picked with probability proportional to that
bin's failure rate (uniformly inside the bin); the rest draw from the whole ranges as usual.
Evaluation never uses it: the trainer hands it to the training env only (``train.target_focus``).
"""

from __future__ import annotations

import torch


class TargetFocus:
    """Per-bin success rates of the recent episodes and the failure-weighted target draw."""

    def __init__(self, r: list[float], z: list[float], bins: list[int], share: float, window: int):
        if not 0.0 < share <= 1.0:
            raise ValueError(f"target focus share must be in (0, 1], got {share}")
        if len(bins) != 2 or min(bins) < 1 or window < 1:
            raise ValueError(f"target focus needs bins [n_r, n_z] >= 1 and window >= 1, got {bins}, {window}")
        self.lo = torch.tensor([float(r[0]), float(z[0])], dtype=torch.float64)
        self.hi = torch.tensor([float(r[1]), float(z[1])], dtype=torch.float64)
        self.bins = torch.tensor([int(b) for b in bins])
        self.share, self.window = float(share), int(window)
        self.success = torch.zeros(int(self.bins.prod()), dtype=torch.float64)  # running rate per bin
        self.seen = torch.zeros_like(self.success)  # episodes counted per bin (capped at window)

    def bin_of(self, target: torch.Tensor) -> torch.Tensor:
        """Flat bin index [k] of targets [k, 2] (r, z); targets outside the ranges go to the edge bins."""
        u = (target.to(torch.float64) - self.lo) / (self.hi - self.lo)
        ij = (u * self.bins).floor().long().clamp(torch.zeros(2, dtype=torch.long), self.bins - 1)
        return ij[:, 0] * self.bins[1] + ij[:, 1]

    def update(self, target: torch.Tensor, success: torch.Tensor) -> None:
        """Count ended episodes: targets [k, 2] and their success [k] (bool or 0/1)."""
        b = self.bin_of(target)
        n = torch.bincount(b, minlength=self.success.numel()).double()
        hits = torch.bincount(b, weights=success.reshape(-1).double(), minlength=self.success.numel())
        has = n > 0
        self.seen = torch.minimum(self.seen + n, torch.full_like(self.seen, self.window))
        w = torch.where(has, torch.minimum(n / self.seen.clamp_min(1.0), torch.ones_like(n)), torch.zeros_like(n))
        self.success = torch.where(has, (1 - w) * self.success + w * hits / n.clamp_min(1.0), self.success)

    def weights(self) -> torch.Tensor:
        """The focused draw's probability of each bin: its failure rate, normalized (uniform when
        every bin succeeds)."""
        fail = (1.0 - self.success).clamp_min(0.0)
        return fail / fail.sum() if float(fail.sum()) > 0 else torch.full_like(fail, 1.0 / fail.numel())

    def sample(self, n: int, gen: torch.Generator) -> torch.Tensor:
        """Targets [n, 2]: a ``share`` of them from failure-weighted bins, the rest uniform."""
        u = torch.rand(n, 2, generator=gen, dtype=torch.float64)
        focused = torch.rand(n, generator=gen, dtype=torch.float64) < self.share
        b = torch.multinomial(self.weights(), n, replacement=True, generator=gen)
        ij = torch.stack([b // self.bins[1], b % self.bins[1]], dim=-1).double()
        cell = torch.where(focused[:, None], (ij + u) / self.bins, u)
        return self.lo + cell * (self.hi - self.lo)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The running rates, for a checkpoint."""
        return {"success": self.success.clone(), "seen": self.seen.clone()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore ``state_dict()``'s rates (same bins)."""
        if state["success"].shape != self.success.shape:
            raise ValueError(f"target focus state has {state['success'].numel()} bins, this one {self.success.numel()}")
        self.success, self.seen = state["success"].clone().double(), state["seen"].clone().double()
