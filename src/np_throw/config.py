"""Configuration machinery: typed dataclasses from YAML, one override grammar, clear errors.

Each subsystem owns its config dataclasses next to its code (``np_throw.envs.config``,
``np_throw.train_config``, ``np_throw.sysid.config``, ``np_throw.planning.config``,
``np_throw.deploy.config``); this module only loads them. The dataclass defaults are the one
source of every default, and the YAML files under ``configs/`` hold only what differs from
them. A YAML file has one top-level section per owner (``env``, ``train``, ``sysid``, ``plan``,
``deploy``); an override is ``section.key.path=value`` everywhere (``env.sim.timestep=0.002``).
The shipped configs are package data: ``config_file("cpu")`` finds ``configs/cpu.yaml`` from
any directory. Units are SI (m, kg, s, rad).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

SECTIONS = ("env", "train", "sysid", "plan", "deploy")  # the owners of a config file's top-level sections


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of range; the message names it."""


def range_field(lo: float, hi: float) -> Any:
    """A dataclass field holding the range ``[lo, hi]``."""
    return dataclasses.field(default_factory=lambda: [lo, hi])


def check(cond: bool, name: str, msg: str) -> None:
    """Raise ConfigError ``name: msg`` unless ``cond``."""
    if not cond:
        raise ConfigError(f"{name}: {msg}")


def check_range(cfg: Any, section: str, name: str, lo: float | None = None, hi: float | None = None,
                positive: bool = False) -> None:
    """Check that ``cfg.<name>`` is a finite ``[low, high]`` within the bounds given."""
    vals = getattr(cfg, name)
    full = f"{section}.{name}"
    check(isinstance(vals, (list, tuple)) and len(vals) == 2, full, f"expected [low, high], got {vals!r}")
    a, b = float(vals[0]), float(vals[1])
    check(math.isfinite(a) and math.isfinite(b), full, f"values must be finite, got {vals!r}")
    check(a <= b, full, f"low {a} > high {b}")
    if positive:
        check(a > 0, full, f"must be > 0, got {a}")
    if lo is not None:
        check(a >= lo, full, f"must be >= {lo}, got {a}")
    if hi is not None:
        check(b <= hi, full, f"must be <= {hi}, got {b}")


def check_finite(cfg: Any, prefix: str) -> None:
    """Raise ConfigError for the first number of dataclass ``cfg`` (nested dataclasses, lists
    and dicts included) that is NaN or infinite: no field takes an infinite value."""
    def walk(value: Any, name: str) -> None:
        if dataclasses.is_dataclass(value):
            for f in dataclasses.fields(value):
                walk(getattr(value, f.name), f"{name}.{f.name}")
        elif isinstance(value, dict):
            for k, v in value.items():
                walk(v, f"{name}.{k}")
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                walk(v, f"{name}[{i}]")
        elif isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{name}: must be a finite number, got {value}")

    walk(cfg, prefix)


# ---------------------------------------------------------------- dataclasses <-> dicts


def _resolve_type(tp: Any) -> Any:
    """Strip Optional / union wrappers to the dataclass type, if any."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def from_dict(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a nested dict; unknown keys raise ConfigError."""
    if not isinstance(data, dict):
        got = "nothing" if data is None else type(data).__name__
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: expected a mapping, got {got}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: unknown keys {sorted(unknown)} (known: {sorted(names)})")
    kwargs = {}
    for key, value in data.items():
        tp = _resolve_type(hints[key])
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            kwargs[key] = from_dict(tp, value, f"{prefix}{key}.")
        else:
            kwargs[key] = _coerce(tp, value, f"{prefix}{key}")
    return cls(**kwargs)


def _coerce(tp: Any, value: Any, name: str) -> Any:
    """Convert YAML scalars to the field's type (PyYAML reads ``3e-4`` as a string); numbers must
    be finite, strings strings, and the values of a ``dict[str, float]`` numbers too."""
    if value is None:
        return None
    try:
        if tp is float:
            if isinstance(value, bool):
                raise ValueError
            out = float(value)
            if not math.isfinite(out):
                raise ConfigError(f"{name}: must be a finite number, got {value!r}")
            return out
        if tp is int:
            if isinstance(value, bool) or float(value) != int(float(value)):
                raise ValueError
            return int(float(value))
        if tp is bool:
            if not isinstance(value, bool):
                raise ValueError
            return value
        if tp is str:
            if not isinstance(value, str):
                raise ValueError
            return value
        if typing.get_origin(tp) is list:
            (inner,) = typing.get_args(tp) or (Any,)
            if not isinstance(value, (list, tuple)):
                raise ValueError
            if dataclasses.is_dataclass(inner):
                return [from_dict(inner, v, f"{name}[{i}].") for i, v in enumerate(value)]
            return [_coerce(inner, v, f"{name}[{i}]") for i, v in enumerate(value)]
        if typing.get_origin(tp) is dict:
            if not isinstance(value, dict):
                raise ValueError
            _, inner = typing.get_args(tp) or (str, Any)
            return {k: _coerce(inner, v, f"{name}.{k}") for k, v in value.items()}
    except ConfigError:
        raise
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{name}: expected {getattr(tp, '__name__', tp)}, got {value!r}") from None
    return value


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict of a config dataclass (for saving beside a run)."""
    return dataclasses.asdict(cfg)


# ---------------------------------------------------------------- overrides


def parse_override(item: str) -> tuple[list[str], Any]:
    """Split ``a.b.c=value`` into the key path and a YAML-parsed value."""
    if "=" not in item:
        raise ConfigError(f"override {item!r}: expected key=value")
    key, raw = item.split("=", 1)
    try:
        value = load_yaml(raw)
    except yaml.YAMLError as err:
        raise ConfigError(f"override {item!r}: not valid YAML ({' '.join(str(err).split())})") from None
    return key.strip().split("."), value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Set ``key.path=value`` items into a nested dict (in place, returned)."""
    for item in overrides:
        path, value = parse_override(item)
        node = data
        for part in path[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {part} is not a section")
        node[path[-1]] = value
    return data


def override_section(item: str) -> str:
    """The section an override ``section.key=value`` is for; ConfigError when it names none."""
    key = item.split("=", 1)[0].strip()
    head = key.split(".", 1)[0]
    if head not in SECTIONS or "." not in key:
        raise ConfigError(f"override {item!r}: expected section.key=value with a section of {list(SECTIONS)}")
    return head


def section_overrides(overrides: list[str] | None, section: str) -> list[str]:
    """The overrides of ``section`` (``section.key=value``) with the section prefix removed; an
    override of a section no owner knows raises ConfigError."""
    return [item.split(".", 1)[1] for item in overrides or [] if override_section(item) == section]


def check_sections(overrides: list[str] | None, allowed: tuple[str, ...], who: str) -> None:
    """Raise ConfigError for an override whose section ``who`` does not read."""
    for item in overrides or []:
        if override_section(item) not in allowed:
            raise ConfigError(f"override {item!r}: {who} takes {' / '.join(s + '.key=value' for s in allowed)}")


def with_overrides(cfg: Any, section: str, overrides: list[str] | None) -> Any:
    """A validated copy of config dataclass ``cfg`` (the ``section`` one) with ``section.*`` overrides."""
    items = section_overrides(overrides, section)
    data = apply_overrides(to_dict(cfg), items)
    return from_dict(type(cfg), data, f"{section}.").validate()


# ---------------------------------------------------------------- files


def config_file(name: str | Path) -> Path:
    """The YAML file ``name``: an existing path, or a shipped config by name (``cpu``,
    ``cpu.yaml`` or ``configs/cpu.yaml``), found in the installed package."""
    p = Path(name)
    if p.is_file():
        return p
    shipped = resources.files("np_throw") / "configs" / (p.name if p.suffix else f"{p.name}.yaml")
    if p.parent in (Path("."), Path("configs")) and shipped.is_file():  # a name, not a path elsewhere
        return Path(str(shipped))
    raise ConfigError(f"config file not found: {p} (shipped: {', '.join(shipped_configs())})")


def shipped_configs() -> list[str]:
    """Names of the configs shipped with the package."""
    return sorted(f.name[:-5] for f in (resources.files("np_throw") / "configs").iterdir() if f.name.endswith(".yaml"))


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml's safe loader, refusing a mapping that gives a key twice (yaml keeps the last one)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            line = key_node.start_mark.line + 1
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice (lines {seen[key]} and {line}): remove one",
                    key_node.start_mark)
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _UniqueKeyLoader.construct_mapping)


def load_yaml(text: str | Any) -> Any:
    """``yaml.safe_load`` of a string or stream that refuses a key given twice in one mapping."""
    return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Load a config file's mapping (see ``config_file``); a clear error when the file is missing
    or malformed, or a top-level section is unknown."""
    p = config_file(path)
    try:
        with p.open() as fh:
            data = load_yaml(fh)
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ConfigError(f"{p}: not valid YAML ({' '.join(str(err).split())})") from None
    except OSError as err:
        raise ConfigError(f"{p}: cannot be read ({err.strerror})") from None
    if data is None:
        raise ConfigError(f"{p}: the file is empty (a config lists at least one section, e.g. env: {{}})")
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be a mapping")
    unknown = set(data) - set(SECTIONS)
    if unknown:
        raise ConfigError(f"{p}: unknown sections {sorted(unknown)} (known: {list(SECTIONS)})")
    return data


def section_data(source: str | Path | dict[str, Any] | None, section: str) -> dict[str, Any]:
    """The ``section:`` mapping of a YAML file or a whole-config dict (None: empty)."""
    if source is None:
        return {}
    data = source if isinstance(source, dict) else read_yaml(source)
    if section not in data:
        return {}
    value = data[section]
    if not isinstance(value, dict):
        raise ConfigError(f"{section}: expected a mapping, got {'nothing' if value is None else repr(value)}")
    return dict(value)


def load_section(cls: type, section: str, source: str | Path | dict[str, Any] | None = None,
                 overrides: list[str] | None = None) -> Any:
    """Config dataclass ``cls`` from the ``section:`` of a YAML file or dict (None: defaults), with
    the ``section.key=value`` items of ``overrides`` (e.g. ``plan.safety.ee_speed_limit=4.5``)."""
    data = apply_overrides(section_data(source, section), section_overrides(overrides, section))
    return from_dict(cls, data, f"{section}.").validate()
