"""The PPO loss of training: TorchRL's ``ClipPPOLoss`` for the actor, plus what the authors'
rl_games PPO has and it lacks.

- the exact KL between the collecting Gaussian (its ``loc`` / ``scale``, stored in the batch by
  the collector) and the current one, for the adaptive learning rate: unlike the sampled
  estimate it is never below zero and falls to 0 when the policy stops moving;
- a bounds loss on Gaussian means beyond +-``bounds_soft`` (the env clips the sample; nothing
  else keeps an unbounded mean near the action range);
- the critic's loss on normalized returns (``ValueNorm``) when the critic has one, else on
  returns; reported apart, so that the trainer can step the critic with its own optimizer;
- the Gaussian's closed-form entropy (the exploration it measures: of the pre-squash Gaussian
  for a tanh policy, not the squash's Jacobian).
"""

from __future__ import annotations

import math
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.objectives import ClipPPOLoss

from np_throw.modules import value_norm_of

HALF_LOG_2PI_E = 0.5 * math.log(2 * math.pi * math.e)


def gaussian_kl(loc0: torch.Tensor, scale0: torch.Tensor, loc1: torch.Tensor, scale1: torch.Tensor) -> torch.Tensor:
    """KL(N(loc0, scale0) || N(loc1, scale1)) of diagonal Gaussians, summed over the last dim."""
    return (torch.log(scale1 / scale0) + (scale0**2 + (loc0 - loc1) ** 2) / (2 * scale1**2) - 0.5).sum(-1)


def gaussian_entropy(scale: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian, summed over the last dim."""
    return (HALF_LOG_2PI_E + torch.log(scale)).sum(-1)


def bounds_loss(loc: torch.Tensor, soft: float) -> torch.Tensor:
    """Mean over the batch of sum_j relu(|loc_j| - soft)^2."""
    return ((loc - soft).clamp_min(0) ** 2 + (-soft - loc).clamp_min(0) ** 2).sum(-1).mean()


class ThrowPPOLoss(ClipPPOLoss):
    """ClipPPOLoss (actor terms) with the exact KL, a bounds loss and a separate critic loss.

    Its output adds ``loss_bounds`` (already weighted), ``kl_exact``, ``entropy_gaussian`` and
    ``loss_critic`` (weighted by ``critic_coef``); the trainer sums the actor's losses and the
    critic's apart.
    """

    def __init__(self, actor: Any, critic: Any, *, clip: float, entropy_coef: float, critic_coef: float,
                 normalize_advantage: bool, bounds_coef: float = 0.0, bounds_soft: float = 1.1):
        super().__init__(actor, critic, clip_epsilon=clip, entropy_bonus=entropy_coef > 0,
                         entropy_coeff=entropy_coef, critic_coeff=0.0, normalize_advantage=normalize_advantage)
        self.bounds_coef, self.bounds_soft = float(bounds_coef), float(bounds_soft)
        self.critic_coef = float(critic_coef)
        self.critic = critic
        self._current: TensorDictBase | None = None

    def _get_cur_log_prob(self, tensordict: TensorDictBase, params: Any = None) -> Any:
        out = super()._get_cur_log_prob(tensordict, params)
        if params is None:  # the current policy: get_dist wrote its loc and scale into tensordict
            self._current = tensordict
        return out

    def critic_loss(self, tensordict: TensorDictBase) -> torch.Tensor:
        """critic_coef x mean squared error of the value, in normalized units when the critic has a ValueNorm."""
        value = self.critic(tensordict.select(*self.critic.in_keys).copy()).get("state_value")
        target = tensordict.get(self.tensor_keys.value_target, None)
        if target is None:
            raise KeyError(f"the batch has no {self.tensor_keys.value_target!r}: run GAE on it before the loss")
        norm = value_norm_of(self.critic)
        if norm is not None:
            value, target = norm.normalize(value), norm.normalize(target)
        return self.critic_coef * (value - target).pow(2).mean()

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """ClipPPOLoss's actor terms plus the terms of the class docstring."""
        out = super().forward(tensordict)
        cur, self._current = self._current, None
        loc, scale = cur.get("loc"), cur.get("scale")
        with torch.no_grad():
            out.set("kl_exact", gaussian_kl(tensordict.get("loc"), tensordict.get("scale"), loc, scale).mean())
            out.set("entropy_gaussian", gaussian_entropy(scale).mean())
        out.set("loss_bounds", self.bounds_coef * bounds_loss(loc, self.bounds_soft) if self.bounds_coef > 0
                else torch.zeros((), device=loc.device))
        out.set("loss_critic", self.critic_loss(tensordict))
        return out
