"""The throwing environment: model, batched physics, task, TorchRL env and transforms.

The names below load on first use, so that ``np_throw.envs.config`` and the physics (which
``np_throw.sysid`` and the planning tools need) import without TorchRL.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "ThrowEnv": "throw_env", "CRITIC_KEYS": "throw_env",
    "JerkIntegrator": "transforms", "LAST_ACTION_KEY": "transforms", "POLICY_STATE_KEYS": "transforms",
    "RunningNorm": "normalization", "EnvConfig": "config", "load_env_config": "config",
    **{name: "stack" for name in ("make_env", "make_integrator", "vecnorm_of", "make_gym_env",
                                  "make_gym_vector_env", "POLICY_KEYS", "CRITIC_OBS_KEYS")},
}

__all__ = ["ThrowEnv", "JerkIntegrator", "RunningNorm", "make_env", "make_integrator", "vecnorm_of",
           "make_gym_env", "make_gym_vector_env", "POLICY_KEYS", "CRITIC_OBS_KEYS"]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    globals()[name] = value
    return value
