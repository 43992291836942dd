"""Reading a section: a TOML table checked key by key into its dataclass.

Generic over the sections (:mod:`groundstation.config.schema`): a key the class does not
declare, a value of the wrong type, or one that fails its setting's check is a
:class:`ConfigError` that names the section, the key and the value
(``[safety].pose_timeout_s = -1.0: must be a positive number``). A key that was renamed
gets an error naming its new name (:data:`RENAMED`).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any

from groundstation.settings import SettingError, show


class ConfigError(ValueError):
    """A configuration problem; the message names the section, key and value."""


RENAMED = {("safety", "heartbeat_timeout_s"): "link_timeout_s"}
"""Keys that were renamed: ``(section, old key) -> new key``, for the error an old file gets."""


def build_section(section: str, cls: type, table: dict[str, Any]) -> Any:
    """The section ``cls`` from its TOML ``table``; :class:`ConfigError` names a bad key."""
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for key, value in table.items():
        if key not in known:
            renamed = RENAMED.get((section, key))
            hint = f"; it is now [{section}].{renamed}" if renamed else ""
            raise ConfigError(
                f"unknown key [{section}].{key}{hint}; known: {', '.join(sorted(known))}"
            )
        values[key] = _coerce(section, key, value, hints[key])
    try:
        return cls(**values)
    except SettingError as exc:
        raise ConfigError(f"[{section}].{exc.key} = {show(exc.value)}: {exc.problem}") from None


def _coerce(section: str, key: str, value: Any, hint: Any) -> Any:
    where = f"[{section}].{key} = {value!r}"
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: must be an integer")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: must be a number")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: must be a string")
        return value
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: must be a list")
        args = typing.get_args(hint)
        if len(value) != len(args):
            raise ConfigError(f"{where}: must have {len(args)} entries")
        return tuple(_coerce(section, key, v, a) for v, a in zip(value, args, strict=True))
    if isinstance(hint, types.UnionType):
        raise ConfigError(f"{where}: unsupported optional value")
    raise ConfigError(f"{where}: unsupported type {hint!r}")
