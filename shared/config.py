"""Typed configs: each field's range declared with the field, one check, a JSON round trip.

A config is a frozen dataclass deriving from :class:`Config`. A field with a range is declared
with :func:`bounded` (``n_points: int = bounded(1028, ge=1)``); constructing the config checks every
such range (each element of a tuple field), every ``Literal`` field's value and that every real
number is finite, and raises ``ValueError`` naming the class, the field and its range. A class with
a rule between fields (``low <= high``) adds it in its own ``__post_init__`` after ``super()``'s.

:func:`from_dict` turns JSON back into the class (what ``to_dict`` wrote, or a saved file): every
value's JSON type is checked against its annotation (nested dataclasses, tuples, ``Literal``,
``Mapping[str, X]``, scalars), unknown keys are refused by name, missing ones take the defaults, and
a field renamed with ``bounded(..., former="old_name")`` still reads files that carry the old name.

Why not pydantic dataclasses: they convert values on construction (``"3"`` becomes 3 in lax mode)
and add their own ``__init__`` and ``__eq__`` handling to classes the hot paths and tests build and
compare by the thousand; plain dataclasses plus this one small module keep the classes exactly
what they were, with validation only where JSON comes in.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import json
import math
import typing
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal, Self

_BOUNDS = "bounds"
_FORMER = "former"


def bounded(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING,
            ge: float | None = None, gt: float | None = None, le: float | None = None, lt: float | None = None,
            former: str | None = None) -> Any:
    """A dataclass field whose value (or every element of a tuple value) must lie in the given range.

    ``former`` is the field's previous name, still accepted by :func:`from_dict` in saved JSON.
    """
    metadata: dict[str, Any] = {_BOUNDS: (ge, gt, le, lt)}
    if former is not None:
        metadata[_FORMER] = former
    return dataclasses.field(default=default, default_factory=default_factory, metadata=metadata)


class Config:
    """Base of the project's frozen dataclass configs: checked on construction, saved and loaded as JSON."""

    def __post_init__(self) -> None:
        validate(self)

    def to_dict(self) -> dict[str, Any]:
        return jsonable(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: Any) -> Self:
        return from_dict(cls, data)

    @classmethod
    def from_json(cls, text: str | bytes) -> Self:
        return cls.from_dict(json.loads(text))

    @classmethod
    def load(cls, path: Path) -> Self:
        """The config saved in ``path`` (``ValueError`` naming the file and the field when it is not one)."""
        try:
            return cls.from_json(path.read_bytes())
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None


def config_field(cls: type, name: str, description: str) -> Any:
    """A pydantic ``Field`` for a setting that fills ``cls.name``: the config field's default and range,
    so a flag's help and check say what the config says, declared once, in the config."""
    import pydantic

    spec = next((f for f in dataclasses.fields(cls) if f.name == name), None)
    if spec is None or spec.default is dataclasses.MISSING:
        raise TypeError(f"{cls.__name__}.{name} is not a config field with a default")
    ge, gt, le, lt = spec.metadata.get(_BOUNDS, (None, None, None, None))
    return pydantic.Field(default=spec.default, ge=ge, gt=gt, le=le, lt=lt, description=description)


def validate(config: Any) -> None:
    """Raise ``ValueError`` naming the first field of ``config`` out of its declared range or ``Literal``."""
    name = type(config).__name__
    hints = _hints(type(config))
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        values = value if isinstance(value, tuple) else (value,)
        if typing.get_origin(hints[f.name]) is Literal and value not in typing.get_args(hints[f.name]):
            raise ValueError(f"{name}.{f.name} must be one of {typing.get_args(hints[f.name])}, got {value!r}")
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            raise ValueError(f"{name}.{f.name} must be finite, got {value}")
        bounds = f.metadata.get(_BOUNDS)
        if bounds is not None and not all(_within(v, *bounds) for v in values):
            raise ValueError(f"{name}.{f.name} must be {_interval(*bounds)}, got {value}")


def _within(value: float, ge: float | None, gt: float | None, le: float | None, lt: float | None) -> bool:
    return ((ge is None or value >= ge) and (gt is None or value > gt)
            and (le is None or value <= le) and (lt is None or value < lt))


def _interval(ge: float | None, gt: float | None, le: float | None, lt: float | None) -> str:
    """``>= 1``, ``> 0``, ``in (0, 1]``: how a message states the range."""
    low = f"[{ge}" if ge is not None else f"({gt}" if gt is not None else None
    high = f"{le}]" if le is not None else f"{lt})" if lt is not None else None
    if low is None or high is None:
        return " and ".join(f"{op} {v}" for op, v in ((">=", ge), (">", gt), ("<=", le), ("<", lt)) if v is not None)
    return f"in {low}, {high}"


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def jsonable(value: Any) -> Any:
    """Nested dataclasses, mappings, tuples and enums as plain JSON values (for saving configs)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, enum.Enum):
        return value.value
    return value


def from_dict(cls: type, data: Any, path: str = "") -> Any:
    """The dataclass ``cls`` built from a JSON object, or ``ValueError`` naming the field (``path``) at fault."""
    where = path or cls.__name__
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    fields = dataclasses.fields(cls)
    renamed = {f.metadata[_FORMER]: f.name for f in fields if _FORMER in f.metadata and f.metadata[_FORMER] in data}
    both = sorted(f"{old}/{new}" for old, new in renamed.items() if new in data)
    if both:  # which one would win is an accident of key order
        raise ValueError(f"{where}: a field given under its former and its current name: {', '.join(both)}")
    data = {renamed.get(key, key): value for key, value in data.items()}
    unknown = set(data) - {f.name for f in fields}
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}")
    hints = _hints(cls)
    prefix = f"{path}." if path else ""
    kwargs = {name: _convert(hints[name], value, prefix + name) for name, value in data.items()}
    try:
        return cls(**kwargs)
    except ValueError as e:  # the class's own check names class and field; a nested one needs its path too
        if not path:
            raise
        raise ValueError(f"{path}: {e}") from None


_SCALARS: dict[type, tuple[type, ...]] = {bool: (bool,), int: (int,), float: (int, float), str: (str,)}


def _convert(hint: Any, value: Any, path: str) -> Any:
    """JSON value -> the annotated type, or ``ValueError`` naming the field whose value has the wrong JSON type."""
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, path)
    origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ValueError(f"{path}: expected a list, got {type(value).__name__}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        elif len(value) != len(args):
            raise ValueError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if origin is Mapping:
        if not isinstance(value, dict):
            raise ValueError(f"{path}: expected a JSON object, got {type(value).__name__}")
        item = typing.get_args(hint)[1]
        return MappingProxyType({key: _convert(item, v, f"{path}.{key}") for key, v in value.items()})
    if origin is Literal:
        if not isinstance(value, str) or value not in typing.get_args(hint):
            raise ValueError(f"{path}: {value!r} is not one of {typing.get_args(hint)}")
        return value
    # bool is an int in Python, but true is no point count in JSON
    if not isinstance(value, _SCALARS[hint]) or (hint is not bool and isinstance(value, bool)):
        raise ValueError(f"{path}: expected {hint.__name__}, got {type(value).__name__} {value!r:.40}")
    return float(value) if hint is float else value
