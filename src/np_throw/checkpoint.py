"""Reading a training checkpoint (``latest.pt``, ``best.pt``, a shipped policy) with errors that
name the file and say what is wrong with it, before anything else uses it."""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

REQUIRED_KEYS = ("actor", "config")
SHIPPED_POLICY = "checkpoints/cpu_seed2.pt"  # the repository's trained policy, from its root (checkpoints/README.md)
# (section path, field) -> the value every run written before the field existed had
LEGACY_VALUES = {
    (("env", "robot"), "wrist"): "flipped",
    (("train",), "action_dist"): "tanh_normal",
    (("train",), "critic_lr"): None,
    (("train",), "value_norm"): False,
}


def upgrade_config(data: dict[str, Any]) -> dict[str, Any]:
    """A saved run config (a checkpoint's or a run's config.yaml, a whole dump) in today's terms:
    a field it lacks because it was written before the field existed gets the value that run
    had (``LEGACY_VALUES``: e.g. the flipped wrist), not today's default."""
    for (path, key), value in LEGACY_VALUES.items():
        section = data
        for name in path:
            section = section.get(name) if isinstance(section, dict) else None
        if isinstance(section, dict) and section and key not in section:
            section[key] = value
    return data


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, cut short, not an np_throw checkpoint, or does not fit."""


class UnreadableCheckpoint(CheckpointError):
    """The file is missing, empty, cut short or not a checkpoint at all."""


def read_checkpoint(path: str | Path, required: tuple[str, ...] = REQUIRED_KEYS) -> dict[str, Any]:
    """The checkpoint at ``path`` (on the CPU), checked for the ``required`` keys."""
    p = Path(path)
    if not p.is_file():
        raise UnreadableCheckpoint(f"checkpoint not found: {p}")
    if p.stat().st_size == 0:
        raise UnreadableCheckpoint(f"{p}: the checkpoint is empty (a write that did not finish?)")
    try:
        ck = torch.load(p, map_location="cpu", weights_only=False)
    except (pickle.UnpicklingError, EOFError, zipfile.BadZipFile, RuntimeError, OSError, AttributeError,
            ModuleNotFoundError, UnicodeDecodeError, ValueError) as err:
        raise UnreadableCheckpoint(f"{p}: not a readable checkpoint (cut short or another kind of file: "
                              f"{type(err).__name__}: {str(err)[:200]})") from None
    missing = [k for k in required if not isinstance(ck, dict) or k not in ck]
    if missing:
        raise CheckpointError(f"{p}: not an np_throw checkpoint (no {', '.join(missing)})")
    if isinstance(ck.get("config"), dict):
        upgrade_config(ck["config"])
    return ck


def load_module_state(module: torch.nn.Module, state: dict[str, Any], path: str | Path, what: str) -> None:
    """``module.load_state_dict(state)``, with a CheckpointError naming the file when the shapes
    do not fit (a checkpoint of another network size or observation layout)."""
    try:
        module.load_state_dict(state)
    except RuntimeError as err:
        first = str(err).strip().splitlines()
        raise CheckpointError(f"{path}: its {what} does not fit the network built from its config "
                              f"({first[1].strip() if len(first) > 1 else first[0][:200]})") from None
