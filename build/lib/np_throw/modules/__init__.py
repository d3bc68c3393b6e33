"""Actor and critic: GELU MLPs over the env's ("policy", ...) and ("critic", ...) keys.

The actor reads only the policy keys and outputs a TanhNormal over the normalized jerk
with a state-independent (learned) scale, as the paper's fixed-sigma rl-games policy; the
critic (asymmetric) also reads the privileged critic keys.

``matmul_dtype="bfloat16"`` runs the inner layers' matrix products in bfloat16 (autocast;
faster on AMX / AVX512-BF16 CPUs and on CUDA) while the first layer, which
reads the raw normalized observations, and the output layer stay float32: rounding the inputs
or the outputs to bfloat16 moves the policy's log-probabilities by several per cent, the inner
layers by far less (``python -m np_throw.tools.bench_update`` measures both).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from np_throw.envs import CRITIC_OBS_KEYS, POLICY_KEYS

__all__ = ["make_actor", "make_critic", "ConcatMLP", "GaussianHead", "MATMUL_DTYPES"]

MATMUL_DTYPES = {"float32": None, "bfloat16": torch.bfloat16}  # config name -> autocast dtype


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
               device: str | torch.device = "cpu", matmul_dtype: str = "float32") -> ProbabilisticActor:
    """TanhNormal policy over ``env``'s action space reading the policy keys."""
    n_act = int(env.action_spec.shape[-1])
    head = GaussianHead(_width(env, POLICY_KEYS), n_act, hidden, init_log_std, matmul_dtype).to(device)
    module = TensorDictModule(head, in_keys=list(POLICY_KEYS), out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module, in_keys=["loc", "scale"], out_keys=["action"], spec=env.full_action_spec["action"],
        distribution_class=TanhNormal, distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
    )


def make_critic(env: EnvBase, hidden: Sequence[int], device: str | torch.device = "cpu",
                matmul_dtype: str = "float32") -> ValueOperator:
    """State-value network reading the policy and the privileged critic keys."""
    keys = list(POLICY_KEYS) + list(CRITIC_OBS_KEYS)
    net = ConcatMLP(_width(env, keys), 1, hidden, matmul_dtype).to(device)
    return ValueOperator(net, in_keys=keys)
