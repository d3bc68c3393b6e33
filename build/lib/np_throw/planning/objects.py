"""Object models for planning: ``w=.. h=.. m=.. mu_s=.. mu_k=..`` specs and named presets.

The presets approximate the paper's five real-world objects (Section V-B, Fig. "objects"):
sizes from the paper's text where it gives them (the 20 x 20 x 28 cm box), the 790 g of the
wood block, and otherwise typical sizes of such objects (the YCB wood block and chips can);
friction mu_s = 0.5, mu_k = 0.2 as the paper tuned it for all objects. The paper's policy was
told 0.5 kg for every object (``mass_obs``); the simulation uses ``mass``.
"""

from __future__ import annotations

from dataclasses import dataclass

from np_throw.envs.config import OBJECT_FIELDS

SPEC_KEYS = {"m": "mass", "w": "width", "h": "height", "mu_s": "mu_s", "mu_k": "mu_k"}


@dataclass(frozen=True)
class ObjectModel:
    """A planar object: mass (kg), full width and height (m), friction, shape (box | cylinder)
    and the mass the policy is told (None: the true mass)."""

    mass: float
    width: float
    height: float
    mu_s: float
    mu_k: float
    shape: str = "box"
    name: str = "custom"
    mass_obs: float | None = None

    def true_row(self) -> list[float]:
        """(mass, width, height, mu_s, mu_k) as the env's ``object`` rows."""
        return [float(getattr(self, f)) for f in OBJECT_FIELDS]

    def observed_row(self) -> list[float]:
        """What the policy observes (the true row with ``mass_obs``)."""
        row = self.true_row()
        if self.mass_obs is not None:
            row[0] = float(self.mass_obs)
        return row


PRESETS: dict[str, ObjectModel] = {
    # 1 deformable tissue box (cube tissue box, about 12 x 12 x 13 cm, light)
    "tissue_box": ObjectModel(0.15, 0.12, 0.13, 0.5, 0.2, "box", "tissue_box", 0.5),
    # 2 heavy wood block, 790 g (YCB wood block, about 8.5 x 8.5 x 20 cm)
    "wood_block": ObjectModel(0.79, 0.085, 0.20, 0.5, 0.2, "box", "wood_block", 0.5),
    # 3 tall cylindrical chips can (YCB chips can, about 7.5 cm across, 25 cm tall)
    "chips_can": ObjectModel(0.205, 0.075, 0.25, 0.5, 0.2, "cylinder", "chips_can", 0.5),
    # 4 partially filled bottle (about 7 cm across, 21 cm tall, a third full)
    "bottle": ObjectModel(0.2, 0.07, 0.21, 0.5, 0.2, "cylinder", "bottle", 0.5),
    # 5 large 20 x 20 x 28 cm box (mass not given: the paper's 0.5 kg estimate)
    "large_box": ObjectModel(0.5, 0.20, 0.28, 0.5, 0.2, "box", "large_box", 0.5),
}


def parse_object(tokens: list[str] | str) -> ObjectModel:
    """An ObjectModel from a preset name or ``w=.. h=.. m=.. mu_s=.. mu_k=..`` (optionally
    ``shape=cylinder``), as separate tokens or comma-separated; errors name the bad item."""
    if isinstance(tokens, str):
        tokens = [tokens]
    items = [t for tok in tokens for t in tok.replace(",", " ").split() if t]
    if len(items) == 1 and "=" not in items[0]:
        name = items[0]
        if name not in PRESETS:
            raise ValueError(f"--object: unknown preset {name!r} (known: {sorted(PRESETS)})")
        return PRESETS[name]
    values: dict[str, float] = {}
    shape = "box"
    for item in items:
        if "=" not in item:
            raise ValueError(f"--object: expected key=value, got {item!r}")
        key, raw = item.split("=", 1)
        if key == "shape":
            if raw not in ("box", "cylinder"):
                raise ValueError(f"--object: shape must be box or cylinder, got {raw!r}")
            shape = raw
            continue
        if key not in SPEC_KEYS:
            raise ValueError(f"--object: unknown key {key!r} (known: {sorted(SPEC_KEYS)} and shape)")
        try:
            v = float(raw)
        except ValueError:
            raise ValueError(f"--object: {key} must be a number, got {raw!r}") from None
        if not v > 0:
            raise ValueError(f"--object: {key} must be > 0, got {v}")
        values[SPEC_KEYS[key]] = v
    missing = [k for k, f in SPEC_KEYS.items() if f not in values]
    if missing:
        raise ValueError(f"--object: missing {missing}")
    return ObjectModel(shape=shape, **values)


