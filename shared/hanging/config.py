"""Load a service's frozen config dataclass: defaults, then a TOML file, then environment.

Environment overrides are ``HANGING_<SERVICE>_<FIELD>`` (upper case), parsed by the field's
type. Unknown keys in the file and unparsable values fail at start with the file and field
named, never later.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import typing
from pathlib import Path


class ConfigError(ValueError):
    pass


def _coerce(tp, value, where: str):
    origin = typing.get_origin(tp)
    try:
        if tp is bool:
            if isinstance(value, str):
                if value.lower() in ("1", "true", "yes", "on"):
                    return True
                if value.lower() in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            if not isinstance(value, bool):
                raise ValueError(value)
            return value
        if tp in (int, float, str):
            if tp is not str and isinstance(value, bool):
                raise ValueError(value)
            return tp(value)
        if origin is tuple:
            (inner, *_rest) = typing.get_args(tp)
            items = value.split(",") if isinstance(value, str) else list(value)
            return tuple(_coerce(inner, v, where) for v in items if v != "")
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: cannot read {value!r} as {tp}: {exc}") from None
    return value


def load_config(cls: type, path: str | os.PathLike | None = None, service: str = "",
                env: typing.Mapping[str, str] | None = None, **overrides):
    env = os.environ if env is None else env
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    values: dict[str, object] = {}
    if path:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"{p}: {exc}") from None
        for key, value in data.items():
            if key not in names:
                raise ConfigError(f"{p}: unknown field {key!r} (known: {sorted(names)})")
            values[key] = _coerce(hints[key], value, f"{p}: {key}")
    prefix = f"HANGING_{service.upper()}_" if service else None
    if prefix:
        for name in names:
            if prefix + name.upper() in env:
                values[name] = _coerce(hints[name], env[prefix + name.upper()], prefix + name.upper())
    values.update(overrides)
    return cls(**values)
