"""Actor and critic: GELU MLPs over the env's ("policy", ...) and ("critic", ...) keys.

The actor reads only the policy keys and outputs a Gaussian over the normalized jerk with a
state-independent (learned) scale, as the paper's rl-games policy: an unbounded mean whose
sample the env clips to [-1, 1] (``normal``), or squashed by tanh (``tanh_normal``, the first
policies). The critic (asymmetric) also reads the privileged critic keys; with ``value_norm``
its network learns normalized returns and its output is scaled back (``ValueNorm``).

``matmul_dtype="bfloat16"`` runs the inner layers' matrix products in bfloat16 (autocast;
faster on AMX / AVX512-BF16 CPUs and on CUDA) while the first layer, which
reads the raw normalized observations, and the output layer stay float32: rounding the inputs
or the outputs to bfloat16 moves the policy's log-probabilities by several per cent, the inner
layers by far less. ``python -m np_throw.tools.bench_update`` measures the update with float32
and with bfloat16 inner layers.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, TanhNormal, ValueOperator

from np_throw.envs import CRITIC_OBS_KEYS, POLICY_KEYS

__all__ = ["make_actor", "make_critic", "value_norm_of", "ConcatMLP", "GaussianHead", "NormalizedCritic", "ValueNorm",
           "MATMUL_DTYPES", "ACTION_DISTS"]

MATMUL_DTYPES = {"float32": None, "bfloat16": torch.bfloat16}  # config name -> autocast dtype
ACTION_DISTS = ("normal", "tanh_normal")  # train.action_dist


class ConcatMLP(nn.Module):
    """Concatenates its inputs on the last dim and runs a GELU MLP (inner layers in
    ``matmul_dtype``, first and last in float32)."""

    def __init__(self, in_features: int, out_features: int, hidden: Sequence[int], matmul_dtype: str = "float32"):
        super().__init__()
        if matmul_dtype not in MATMUL_DTYPES:
            raise ValueError(f"matmul_dtype must be one of {list(MATMUL_DTYPES)}, got {matmul_dtype!r}")
        self.mlp = MLP(in_features=in_features, out_features=out_features, num_cells=list(hidden),
                       activation_class=nn.GELU)
        self.low = MATMUL_DTYPES[matmul_dtype]
        n = len(self.mlp)
        self._split = (2, n - 1)  # layers [2, n-1): after the first Linear + GELU, before the last Linear

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        """[..., sum(in)] -> [..., out] (float32)."""
        x = torch.cat(xs, dim=-1)
        a, b = self._split
        if self.low is None or b <= a:  # no inner layer (fewer than two hidden layers)
            return self.mlp(x)
        layers = list(self.mlp)
        for layer in layers[:a]:
            x = layer(x)
        with torch.autocast(device_type=x.device.type, dtype=self.low):
            for layer in layers[a:b]:
                x = layer(x)
        return layers[b](x.float())


class GaussianHead(nn.Module):
    """MLP mean with a state-independent log std: returns (loc, scale)."""

    def __init__(self, in_features: int, n_actions: int, hidden: Sequence[int], init_log_std: float,
                 matmul_dtype: str = "float32"):
        super().__init__()
        self.body = ConcatMLP(in_features, n_actions, hidden, matmul_dtype)
        self.log_std = nn.Parameter(torch.full((n_actions,), float(init_log_std)))

    def forward(self, *xs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Inputs -> (loc [..., A], scale [..., A])."""
        loc = self.body(*xs)
        return loc, self.log_std.clamp(-5.0, 2.0).exp().expand_as(loc)


def _width(env: EnvBase, keys: Sequence) -> int:
    return sum(int(env.observation_spec[k].shape[-1]) for k in keys)


def make_actor(env: EnvBase, hidden: Sequence[int], init_log_std: float = 0.0,
               device: str | torch.device = "cpu", matmul_dtype: str = "float32",
               action_dist: str = "normal") -> ProbabilisticActor:
    """Gaussian policy (``action_dist``: normal or tanh_normal) over ``env``'s action space
    reading the policy keys; it writes the distribution's ``loc`` and ``scale`` beside the action."""
    if action_dist not in ACTION_DISTS:
        raise ValueError(f"action_dist must be one of {ACTION_DISTS}, got {action_dist!r}")
    n_act = int(env.action_spec.shape[-1])
    head = GaussianHead(_width(env, POLICY_KEYS), n_act, hidden, init_log_std, matmul_dtype).to(device)
    module = TensorDictModule(head, in_keys=list(POLICY_KEYS), out_keys=["loc", "scale"])
    dist = ({"distribution_class": IndependentNormal, "distribution_kwargs": {}} if action_dist == "normal" else
            {"distribution_class": TanhNormal, "distribution_kwargs": {"low": -1.0, "high": 1.0}})
    return ProbabilisticActor(module, in_keys=["loc", "scale"], out_keys=["action"],
                              spec=env.full_action_spec["action"], return_log_prob=True, **dist)


def mean_action(actor: ProbabilisticActor, td, action_dist: str) -> torch.Tensor:
    """The deterministic action of a ``make_actor`` policy for the policy keys of ``td``, with
    gradients: ``tanh(loc)`` for tanh_normal, the mean ``loc`` itself for normal (whose clipping
    by the env would stop the gradient)."""
    head = actor.module[0].module
    device = next(head.parameters()).device
    loc = head(*[td[k].to(device) for k in POLICY_KEYS])[0].float()
    return torch.tanh(loc) if action_dist == "tanh_normal" else loc


class ValueNorm(nn.Module):
    """Running mean and std of the value targets (buffers, saved with the critic):
    ``normalize`` maps returns to the network's scale, ``forward`` maps its output back."""

    def __init__(self, decay: float = 0.9):
        super().__init__()
        self.decay = decay  # weight of the old statistics at each update (one per iteration)
        self.register_buffer("mean", torch.zeros(()))
        self.register_buffer("var", torch.ones(()))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    @torch.no_grad()
    def update(self, targets: torch.Tensor) -> None:
        """Blend in a batch of value targets (the first batch sets the statistics)."""
        m, v = targets.float().mean(), targets.float().var(unbiased=False)
        w = 0.0 if int(self.count) == 0 else self.decay
        self.mean.copy_(w * self.mean + (1 - w) * m)
        self.var.copy_(w * self.var + (1 - w) * v)
        self.count += 1

    @property
    def std(self) -> torch.Tensor:
        """Standard deviation (at least 1e-3 return units)."""
        return self.var.clamp_min(1e-6).sqrt()

    def normalize(self, value: torch.Tensor) -> torch.Tensor:
        """Returns -> the network's units."""
        return (value - self.mean) / self.std

    def forward(self, raw: torch.Tensor) -> torch.Tensor:
        """The network's output -> returns."""
        return raw * self.std + self.mean


class NormalizedCritic(nn.Module):
    """A ConcatMLP whose output is scaled back to returns by its ValueNorm."""

    def __init__(self, net: ConcatMLP):
        super().__init__()
        self.net, self.value_norm = net, ValueNorm()

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        """Inputs -> value in return units."""
        return self.value_norm(self.net(*xs))


def make_critic(env: EnvBase, hidden: Sequence[int], device: str | torch.device = "cpu",
                matmul_dtype: str = "float32", value_norm: bool = False) -> ValueOperator:
    """State-value network reading the policy and the privileged critic keys (with
    ``value_norm``: a NormalizedCritic)."""
    keys = list(POLICY_KEYS) + list(CRITIC_OBS_KEYS)
    net = ConcatMLP(_width(env, keys), 1, hidden, matmul_dtype)
    return ValueOperator((NormalizedCritic(net) if value_norm else net).to(device), in_keys=keys)


def value_norm_of(critic: ValueOperator) -> ValueNorm | None:
    """The critic's ValueNorm, if it has one."""
    return critic.module.value_norm if isinstance(critic.module, NormalizedCritic) else None
