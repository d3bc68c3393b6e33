"""RunningNorm: observation normalization with statistics over the whole run.

torchrl's VecNormV2 keeps moving averages of each feature and of its square and normalizes
with ``var = E[x^2] - E[x]^2``. Two things in it matter for training here:

- with ``reduce_batch_dims=True`` each step weighs ``1 - decay**numel`` (numel = envs x feature
  width): at torchrl's default decay 0.9999 and 1024 envs the statistics cover the last ~4
  steps and swing with the phase of the episodes in flight;
- at ``decay=1.0`` (count-based, every step since the start weighs the same) the subtraction
  rounds below zero for a feature that never varies, and the normalized value is NaN.

RunningNorm is VecNormV2 with the stored ``E[x^2]`` kept at or above ``E[x]^2`` (true of any
average with non-negative weights, so only rounding is undone), which makes ``decay=1.0``
usable: the running mean and variance of everything seen so far, as in SB3's VecNormalize
or rsl_rl's empirical normalization. A decay below 1 behaves as VecNormV2.

The spec of every key it normalizes is an ``Unbounded`` continuous spec of the same shape and
dtype: what comes out is a standardized float, whatever the base env's spec was. VecNormV2
converts only ``Bounded`` specs, so a 0/1 flag (``("critic", "thrown")``, a ``Binary``) kept its
spec and failed ``check_env_specs`` as soon as an object left the tray. The flag stays
normalized: a standardized 0/1 input is as good to the critic as the raw one, and the shipped
checkpoints' statistics include it.

At a partial reset VecNormV2 would update its statistics with every row of the reset
tensordict, counting the envs that did not reset (whose observations the step before already
counted) a second time; RunningNorm counts only the rows that reset.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import VecNormV2


class RunningNorm(VecNormV2):
    """VecNormV2 whose variance never goes negative, so that ``decay=1.0`` (whole run) works."""

    def _clamp_variance(self) -> None:
        """Raise the stored second moment of each feature to at least its squared mean."""
        if self._loc is None:  # not attached to an env yet
            return
        for key in self._loc.keys(True, True):
            v = self._var.get(key)
            v.copy_(v.maximum(self._loc.get(key).pow(2)))

    def set_container(self, container: object) -> None:
        """Attach to the env, without torchrl's notice that batched envs are experimental: the
        batched ThrowEnv is what this class is for, and the tests cover it."""
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Support of .* for containers with non-empty batch-size")
            super().set_container(container)

    def _maybe_convert_bounded(self, in_spec: TensorSpec) -> TensorSpec:
        """The spec of a normalized entry: Unbounded continuous, of ``in_spec``'s shape and
        (floating) dtype, for any kind of leaf spec (VecNormV2 converts only ``Bounded``)."""
        if isinstance(in_spec, Composite):
            return Composite({k: self._maybe_convert_bounded(v) for k, v in in_spec.items()},
                             shape=in_spec.shape, device=in_spec.device)
        spec = super()._maybe_convert_bounded(in_spec)
        if isinstance(spec, Unbounded) and spec.dtype.is_floating_point:
            return spec
        dtype = spec.dtype if spec.dtype.is_floating_point else torch.get_default_dtype()
        return Unbounded(shape=spec.shape, device=spec.device, dtype=dtype)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None or self.frozen or not self.stateful or self._loc is None or bool(mask.all()):
            return super()._reset(tensordict, tensordict_reset)
        rows = mask.reshape(tensordict_reset.batch_size)
        fresh = tensordict_reset.select(*self.in_keys, strict=False)[rows].clone()  # raw, before normalizing
        self.frozen = True
        try:
            out = super()._reset(tensordict, tensordict_reset)
        finally:
            self.frozen = False
        if fresh.numel():
            self._stateful_update(fresh)
        return out

    def _stateful_update(self, data: TensorDictBase) -> None:
        super()._stateful_update(data)
        self._clamp_variance()

    def set_extra_state(self, state: OrderedDict) -> None:
        """Load statistics (also a VecNormV2's) and clamp their variance."""
        super().set_extra_state(state)
        self._clamp_variance()
