"""Settings made of dataclass sections: the one grammar of config.json and `--set KEY=VALUE`.

A config is a dataclass whose fields are dataclass *sections* (`run`, `comoga`, `network`, ...), so a dotted key
such as `comoga.max_kl` names exactly one field. This module reads and writes such configs for every algorithm:
values are coerced to the field's type, unknown keys are refused with the valid ones listed, and `check_settings`
refuses non-finite numbers and out-of-range values before anything is written.
"""

from __future__ import annotations

import json
import math
import types
import typing
from collections.abc import Callable
from dataclasses import asdict, fields
from typing import Any

Check = tuple[bool, str, str, Any]  # (ok, "section.key", what was expected, the value)


class ConfigError(ValueError):
    """A bad configuration value or key; the message names it and what was expected."""


def _section(config: Any, name: str) -> Any:
    names = [f.name for f in fields(config)]
    if name not in names:
        raise ConfigError(f"unknown config section {name!r}; valid keys: {', '.join(flat_keys(config))}")
    return getattr(config, name)


def _field_type(obj: Any, key: str) -> Any:
    hints = typing.get_type_hints(type(obj))
    return hints[key]


def coerce(value: Any, kind: Any, name: str, *, text: bool = True) -> Any:
    """`value` as the type hint `kind` (bool, int, float, str, dict, list[X], tuple[X, ...], tuple[X, Y], X | None),
    else ConfigError naming `name` and the expected type.

    `text=True` also reads the spellings of a command line (`--set`): "true"/"off", "1.5", JSON lists and objects.
    `text=False` takes Python values only (env overrides given as keyword arguments): no string stands for a number
    or a flag, and a bool is never a number."""
    origin = typing.get_origin(kind)
    args = typing.get_args(kind)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        if value is None:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return coerce(value, inner, name, text=text)
    try:
        if kind is bool:
            if isinstance(value, bool):
                return value
            if text and isinstance(value, str):
                if value.lower() in ("1", "true", "yes", "on"):
                    return True
                if value.lower() in ("0", "false", "no", "off"):
                    return False
            if text and isinstance(value, int):
                return bool(value)
            raise ValueError(value)
        if kind in (int, float):
            if isinstance(value, bool) or (not text and not isinstance(value, (int, float))):
                raise ValueError(value)
            if kind is int:
                if isinstance(value, float) and not value.is_integer():
                    raise ValueError(value)
                if not text and not isinstance(value, int):
                    raise ValueError(value)
            return kind(value)
        if kind is str:
            if not isinstance(value, str):
                raise ValueError(value)
            return value
        if text and isinstance(value, str) and (kind in (dict, list) or origin in (dict, list, tuple)):
            value = json.loads(value)
        if kind is dict or origin is dict:
            if not isinstance(value, dict):
                raise ValueError(value)
            return value
        if kind is list or origin is list:
            if not isinstance(value, list):
                raise ValueError(value)
            (item,) = args or (Any,)
            return [coerce(v, item, name, text=text) if item is not Any else v for v in value]
        if origin is tuple:
            if isinstance(value, str) or not isinstance(value, (list, tuple)):
                raise ValueError(value)
            items = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
            if len(items) != len(value):
                raise ValueError(value)
            return tuple(coerce(v, item, name, text=text) for v, item in zip(value, items))
    except (ValueError, TypeError, OverflowError, json.JSONDecodeError):
        pass
    else:
        return value
    raise ConfigError(f"{name}: expected {describe(kind)}, got {value!r}")


def describe(kind: Any) -> str:
    """A type hint in words, for error messages ("a number", "true or false", "a [low, high] pair of numbers")."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    words = {bool: "true or false", int: "an integer", float: "a number", str: "a string", dict: "a JSON object",
             list: "a list"}
    if kind in words:
        return words[kind]
    if origin in (typing.Union, types.UnionType):
        return " or ".join("null" if a is type(None) else describe(a) for a in args)
    if origin is dict:
        return "a JSON object"
    if origin is list or (origin is tuple and len(args) == 2 and args[1] is Ellipsis):
        plural = {int: "integers", float: "numbers", str: "strings"}
        return f"a list of {plural[args[0]]}" if args and args[0] in plural else "a JSON list"
    if origin is tuple:
        if args == (float, float):
            return "a [low, high] pair of numbers"
        return f"a list of {len(args)} values"
    return str(kind)


def _set_field(obj: Any, section: str, key: str, value: Any) -> None:
    names = [f.name for f in fields(obj)]
    if key not in names:
        valid = ", ".join(f"{section}.{n}" for n in names)
        raise ConfigError(f"unknown config key '{section}.{key}'; valid keys in {section}: {valid}")
    setattr(obj, key, coerce(value, _field_type(obj, key), f"{section}.{key}"))


def fill_sections(config: Any, data: Any, validate_fn: Callable[[Any], None],
                  sections: tuple[str, ...] | None = None) -> Any:
    """Set `data[section][key]` on a config of dataclass sections (config.json -> config) and validate it.

    Unknown sections or keys raise ConfigError listing the valid ones; with `sections` given, only those are read
    and other top-level keys are left to the caller.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a JSON object, got {type(data).__name__}")
    for section, values in data.items():
        if sections is not None and section not in sections:
            continue
        target = _section(config, section)
        if not isinstance(values, dict):
            raise ConfigError(f"config section {section!r}: expected an object, got {type(values).__name__}")
        for key, value in values.items():
            _set_field(target, section, key, value)
    validate_fn(config)
    return config


def flat_keys(config: Any) -> list[str]:
    """Every `section.key` of a config made of dataclass sections (TrainConfig, the baselines' configs)."""
    return [f"{f.name}.{g.name}" for f in fields(config) for g in fields(getattr(config, f.name))]


def override_key(config: Any, item: str) -> str | None:
    """The `section.name` that the `--set` item `KEY=VALUE` sets in `config`: KEY itself when it has a dot, else
    the one section with a field KEY (None when no section or several have one). ConfigError without a '='."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. comoga.max_kl=0.02")
    key = item.split("=", 1)[0].strip()
    if "." in key:
        return key
    owners = [f.name for f in fields(config) if key in [g.name for g in fields(getattr(config, f.name))]]
    return f"{owners[0]}.{key}" if len(owners) == 1 else None


def apply_dotted_overrides(config: Any, overrides: list[str], validate_fn: Callable[[Any], None]) -> Any:
    """Apply `section.key=value` strings to any config made of dataclass sections, then `validate_fn` it.

    Values are parsed as JSON where they are lists/dicts; a bare key is accepted when it is unique across sections;
    `run.env_overrides.NAME=VALUE` sets one env override. Shared by every trainer so `--set` means one thing.
    """
    for item in overrides:
        key, value = override_key(config, item), item.split("=", 1)[1]
        if key is None:
            raise ConfigError(f"unknown config key {item.split('=', 1)[0].strip()!r}; "
                              f"valid keys: {', '.join(flat_keys(config))}")
        section, name = key.split(".", 1)
        if name.startswith("env_overrides.") and section == "run":
            config.run.env_overrides[name.split(".", 1)[1]] = _parse_scalar(value)
            continue
        _set_field(_section(config, section), section, name, value)
    validate_fn(config)
    return config


def _parse_scalar(value: str) -> Any:
    try:
        return json.loads(value)
    except json.JSONDecodeError:
        return value


def non_finite_setting(config: Any) -> tuple[str, Any] | None:
    """The first `section.key` (with `[i]` / `.name` inside lists and dicts) holding a NaN or infinite number, and
    that value; None when every number of the config is finite."""
    def walk(value: Any, name: str) -> tuple[str, Any] | None:
        if isinstance(value, float) and not math.isfinite(value):
            return name, value
        items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
        for key, item in items:
            found = walk(item, f"{name}[{key}]" if isinstance(key, int) else f"{name}.{key}")
            if found is not None:
                return found
        return None

    for section, values in asdict(config).items():
        for key, value in values.items():
            found = walk(value, f"{section}.{key}")
            if found is not None:
                return found
    return None


def check_settings(config: Any, checks: list[Check]) -> None:
    """Refuse the first non-finite number of `config`, then the first failed `(ok, name, expected, got)` check."""
    found = non_finite_setting(config)
    if found is not None:
        raise ConfigError(f"{found[0]}: expected a finite number, got {found[1]!r}")
    for ok, name, expected, got in checks:
        if not ok:
            raise ConfigError(f"{name}: expected {expected}, got {got!r}")


