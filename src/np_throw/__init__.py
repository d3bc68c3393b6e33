"""np_throw: learning non-prehensile throwing with a UR5e and a tray (TorchRL over batched MuJoCo).

Importing the package registers the gymnasium id ``np_throw/Throw-v0`` (single and vector entry
points, :mod:`np_throw.envs.gym_api`) when gymnasium is installed; TorchRL and MuJoCo load only
when an env is made.
"""

from __future__ import annotations

import importlib.util

ENV_ID = "np_throw/Throw-v0"


def register_gym() -> bool:
    """Register ``np_throw/Throw-v0`` with gymnasium once; False when gymnasium is not installed."""
    if importlib.util.find_spec("gymnasium") is None:
        return False
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="np_throw.envs.gym_api:make_gym_env",
                           vector_entry_point="np_throw.envs.gym_api:make_gym_vector_env")
    return True


register_gym()
