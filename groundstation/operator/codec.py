"""One codec for every operator message: the fields' type hints are the schema.

Every message of :mod:`groundstation.operator.protocol` is a frozen dataclass deriving
:class:`Message`. One check per field, compiled once from its type hint
(:func:`checker`), both checks a message when it is built, so a message that exists is a
valid one, and decodes one from JSON, so the wire is held to the same schema: a missing
field, a field of the wrong type, an unknown field or an unknown enum value is a
:class:`ProtocolError` that names the field and the value. Types a field may have:
``bool``, ``int``, ``float``, ``str``, an :class:`enum.Enum` (sent as its value), a
:class:`Message` (a JSON object), ``tuple[X, ...]`` and ``tuple[X, Y, Z]`` (JSON
arrays), and unions of those with ``None``.

Non-finite floats: JSON has no NaN or infinity (Python's :mod:`json` writes ``NaN``,
which other parsers refuse). A message never holds one. Given to a field typed
``float | None`` it becomes ``None``, which travels as ``null``: the runtime's NaN means
"no number" (no estimate yet, no solve yet, no reference), and ``None`` says so in the
type. Given to a field typed ``float`` (a time, a rate) it is a :class:`ProtocolError`
where the message is built: a bug to catch there, not a value to send. The encoder
writes strict JSON (``allow_nan=False``) and the decoder refuses ``NaN`` and
``Infinity`` as malformed JSON, so ``from_json(to_json(m)) == m`` for every message.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import json
import math
import numbers
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, Self, Union

RequestId = int | str | None
"""A request's ``id``, echoed in its answer (``None``: none given, or unreadable)."""


class ProtocolError(ValueError):
    """A line or message that does not fit the protocol; the text says where and why.

    ``request_id`` is the offending request's ``id`` when it could be read, so that the
    error reply names the request it answers.
    """

    def __init__(self, reason: str, request_id: RequestId = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.request_id = request_id


class _NotFinite(ProtocolError):
    """A non-finite float: ``None`` where the field allows it, else the error it is."""


class Message:
    """Base of the protocol's frozen dataclasses: checked when built, and JSON both ways.

    ``TYPE`` is the ``"type"`` tag of a message that crosses the socket on its own;
    the parts nested in one (``TYPE`` ``None``) have no tag.
    """

    TYPE: ClassVar[str | None] = None

    def __post_init__(self) -> None:
        for name, hint in schema(type(self)):
            value = getattr(self, name)
            value_checked = checked(value, hint, f"{type(self).__name__}.{name}")
            if value_checked is not value:
                object.__setattr__(self, name, value_checked)  # frozen: normalised once
        self.check(type(self).__name__)

    def check(self, path: str) -> None:
        """Raise :class:`ProtocolError` if the fields, each valid, do not fit together."""

    def to_dict(self) -> dict[str, Any]:
        """The message as JSON-ready values (with its ``"type"`` when it has one)."""
        return {k: plain(v) for k, v in self._fields().items()}

    def _fields(self) -> dict[str, Any]:
        """The ``"type"`` and the fields as held (nested messages, enums, tuples)."""
        out: dict[str, Any] = {} if self.TYPE is None else {"type": self.TYPE}
        for name, _ in schema(type(self)):
            out[name] = getattr(self, name)
        return out

    @classmethod
    def from_dict(cls, data: object, path: str | None = None) -> Self:
        """The message of decoded JSON; :class:`ProtocolError` names what does not fit."""
        path = path or cls.TYPE or cls.__name__
        if not isinstance(data, dict):
            raise ProtocolError(f"{path}: expected an object, got {show(data)}")
        known = {name for name, _ in schema(cls)}
        extra = sorted(k for k in data if k not in known and not (k == "type" and cls.TYPE))
        if extra:
            raise ProtocolError(f"{path}: unknown field {extra[0]!r}")
        if cls.TYPE is not None and data.get("type", cls.TYPE) != cls.TYPE:
            raise ProtocolError(f"{path}: type {data['type']!r} is not {cls.TYPE!r}")
        message = object.__new__(cls)  # checked here, field by field: no second pass
        for f, (name, hint) in zip(dataclasses.fields(cls), schema(cls), strict=True):
            if name in data:
                value = checked(data[name], hint, f"{path}.{name}")
            elif f.default is not dataclasses.MISSING:
                value = f.default
            elif f.default_factory is not dataclasses.MISSING:
                value = f.default_factory()
            else:
                raise ProtocolError(f"{path}: missing field {name!r}")
            object.__setattr__(message, name, value)
        message.check(path)
        return message

    def to_json(self) -> str:
        """One line of strict JSON (no newline)."""
        # json's C encoder walks the tuples; it asks _json_part for messages and enums
        return json.dumps(
            self._fields(), separators=(",", ":"), allow_nan=False, default=_json_part
        )

    @classmethod
    def from_json(cls, text: str | bytes) -> Self:
        """The message of one JSON line; :class:`ProtocolError` when it does not fit."""
        return cls.from_dict(parse(text))


@functools.cache  # a pure function of the class: its hints never change
def schema(cls: type[Message]) -> tuple[tuple[str, Any], ...]:
    """``(name, type hint)`` of each field of a message class, in order."""
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name]) for f in dataclasses.fields(cls))


def checked(value: object, hint: Any, path: str) -> Any:
    """``value`` as a field of type ``hint`` holds it, or :class:`ProtocolError`.

    JSON arrays become tuples, objects messages, strings enum members, integers floats
    where a float is due; a non-finite float becomes ``None`` where ``None`` is allowed.
    """
    return checker(hint)(value, path)


Check = Callable[[Any, str], Any]
"""A compiled check: ``(value, path) -> value as held``, raising :class:`ProtocolError`."""


@functools.cache  # a pure function of the hint: compiled once, a snapshot has thousands
def checker(hint: Any) -> Check:
    """The check of one type hint (the walk over the hint is done here, once)."""
    origin = typing.get_origin(hint)
    if origin is Union or origin is types.UnionType:
        return _union_checker(hint)
    if origin is tuple:
        return _tuple_checker(hint)
    simple = {float: _float, bool: _bool, int: _int, str: _str}.get(hint)
    if simple is not None:
        return simple
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return functools.partial(_enum, hint)
    if isinstance(hint, type) and issubclass(hint, Message):
        return functools.partial(_message, hint)
    raise TypeError(f"the codec has no rule for {hint!r}")


def _missing(path: str, hint: Any) -> ProtocolError:
    return ProtocolError(f"{path}: missing (null), expected {type_name(hint)}")


def _float(value: Any, path: str) -> float:
    if type(value) is float and value - value == 0.0:  # finite (inf - inf and NaN are NaN)
        return value
    if value is None:
        raise _missing(path, float)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ProtocolError(f"{path}: expected a number, got {show(value)}")
    number = float(value)
    if not math.isfinite(number):
        raise _NotFinite(f"{path}: {number} is not finite, and this field has no null")
    return number


def _bool(value: Any, path: str) -> bool:
    if isinstance(value, bool):
        return value
    if value is None:
        raise _missing(path, bool)
    raise ProtocolError(f"{path}: expected true or false, got {show(value)}")


def _int(value: Any, path: str) -> int:
    if type(value) is int:
        return value
    if value is None:
        raise _missing(path, int)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ProtocolError(f"{path}: expected an integer, got {show(value)}")
    return int(value)


def _str(value: Any, path: str) -> str:
    if isinstance(value, str):
        return value
    if value is None:
        raise _missing(path, str)
    raise ProtocolError(f"{path}: expected a string, got {show(value)}")


def _enum(hint: type[enum.Enum], value: Any, path: str) -> enum.Enum:
    if isinstance(value, hint):
        return value
    if value is None:
        raise _missing(path, hint)
    try:
        return hint(value)
    except (ValueError, TypeError):  # TypeError: an unhashable value (a list)
        names = ", ".join(str(m.value) for m in hint)
        label = hint.__name__.lower()
        raise ProtocolError(f"{path}: unknown {label} {value!r} (one of {names})") from None


def _message(hint: type[Message], value: Any, path: str) -> Message:
    if isinstance(value, hint):
        return value  # checked when it was built
    if value is None:
        raise _missing(path, hint)
    return hint.from_dict(value, path)


def _optional_float(value: Any, path: str) -> float | None:
    if type(value) is float:
        return value if value - value == 0.0 else None  # how NaN travels: as null
    if value is None:
        return None
    try:
        return _float(value, path)
    except _NotFinite:
        return None


def _union_checker(hint: Any) -> Check:
    args = typing.get_args(hint)
    optional = type(None) in args
    options = [(a, checker(a)) for a in args if a is not type(None)]
    if optional and options == [(float, _float)]:
        return _optional_float
    if optional and len(options) == 1:
        check_one = options[0][1]

        def check_optional(value: Any, path: str) -> Any:
            return None if value is None else check_one(value, path)

        return check_optional

    def check_union(value: Any, path: str) -> Any:
        if value is None:
            if optional:
                return None
            raise _missing(path, hint)
        errors: list[ProtocolError] = []
        for option, check in options:
            try:
                return check(value, path)
            except _NotFinite:
                if optional and option is float:
                    return None  # how NaN travels: as null, held as None
                raise
            except ProtocolError as exc:
                errors.append(exc)
        if len(errors) == 1:
            raise errors[0]
        raise ProtocolError(f"{path}: expected {type_name(hint)}, got {show(value)}")

    return check_union


def _tuple_checker(hint: Any) -> Check:
    args = typing.get_args(hint)
    if len(args) == 2 and args[1] is Ellipsis:
        item = checker(args[0])

        def check_items(value: Any, path: str) -> tuple[Any, ...]:
            if not isinstance(value, list | tuple):
                raise ProtocolError(f"{path}: expected an array, got {show(value)}")
            try:
                return tuple([item(v, path) for v in value])
            except ProtocolError:  # again, slowly, for the path of the item that failed
                for i, v in enumerate(value):
                    item(v, f"{path}[{i}]")
                raise

        return check_items
    items = [checker(a) for a in args]

    def check_fixed(value: Any, path: str) -> tuple[Any, ...]:
        if not isinstance(value, list | tuple):
            raise ProtocolError(f"{path}: expected an array, got {show(value)}")
        if len(value) != len(items):
            raise ProtocolError(f"{path}: expected {len(items)} items, got {len(value)}")
        try:
            return tuple([c(v, path) for c, v in zip(items, value, strict=True)])
        except ProtocolError:  # again, slowly, for the path of the item that failed
            for i, (c, v) in enumerate(zip(items, value, strict=True)):
                c(v, f"{path}[{i}]")
            raise

    return check_fixed


def _json_part(value: object) -> Any:
    if isinstance(value, Message):
        return value._fields()
    if isinstance(value, enum.Enum):
        return value.value
    raise TypeError(f"not a part of a message: {show(value)}")


def plain(value: object) -> Any:
    """A field's value as JSON holds it (messages as objects, tuples as arrays)."""
    if isinstance(value, Message):
        return value.to_dict()
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple):
        return [plain(v) for v in value]
    return value


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not JSON (a missing number is null)")


def parse(text: str | bytes) -> dict[str, Any]:
    """One JSON object of a line; :class:`ProtocolError` when it is not one."""
    try:
        data = json.loads(text, parse_constant=_no_constant)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"malformed JSON: {exc}") from None
    except RecursionError:  # "[[[[...": deeper than the parser's stack, never ours
        raise ProtocolError("malformed JSON: nested too deep") from None
    if not isinstance(data, dict):
        raise ProtocolError(f"a message is a JSON object, got {show(data)}")
    return data


def request_id_of(data: Mapping[str, Any]) -> RequestId:
    """The ``id`` of a decoded message, when it is one an answer can carry."""
    rid = data.get("id")
    return rid if isinstance(rid, int | str) and not isinstance(rid, bool) else None


def decode(
    text: str | bytes, kinds: Mapping[str, type[Message]], data: dict[str, Any] | None = None
) -> Message:
    """The message of one line, of one of ``kinds`` (by its ``"type"``).

    ``data`` is the line already parsed (when a caller looked at it first).
    """
    data = parse(text) if data is None else data
    rid = request_id_of(data)
    kind = data.get("type")
    cls = kinds.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ProtocolError(f"unknown message type {kind!r} (one of {', '.join(kinds)})", rid)
    try:
        return cls.from_dict(data)
    except ProtocolError as exc:
        raise ProtocolError(exc.reason, rid) from None


def type_name(hint: Any) -> str:
    """A type as an error message names it."""
    if isinstance(hint, type):
        return hint.__name__
    return str(hint).replace("typing.", "")


def show(value: object) -> str:
    """A value as an error message quotes it (shortened)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


__all__ = [
    "Message",
    "ProtocolError",
    "RequestId",
    "checked",
    "checker",
    "decode",
    "parse",
    "plain",
    "request_id_of",
    "schema",
]
