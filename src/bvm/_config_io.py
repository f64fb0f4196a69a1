"""The one checked reader of saved configurations (``config.json``, scenario tables, model files).

Every frozen config dataclass reads its dictionary back through :func:`checked_kwargs`:
unknown keys are refused by name, missing required keys are named, and each value is checked
against the field's annotation before the constructor's own range checks run:

- ``bool`` takes only ``true`` / ``false`` (never the string ``"false"``, never ``0`` / ``1``);
- ``int`` takes integers only (not ``2.5``, not ``True``); ``float`` takes any real number
  (integers too) and stores a float;
- ``str`` takes strings only; ``tuple[...]`` takes a list or tuple of the right length whose
  items are checked in turn; ``X | None`` takes ``null`` or an ``X``;
- a field whose type is itself a config dataclass takes a dictionary, read with that class's
  ``from_dict``.

>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class C:
...     a: tuple[float, float] = (1.0, 2.0)
...     on: bool = True
>>> checked_kwargs(C, {"a": [3, 4]})
{'a': (3.0, 4.0)}
>>> checked_kwargs(C, {"b": 1})
Traceback (most recent call last):
...
ValueError: unknown C keys ['b']; allowed: ['a', 'on']
>>> checked_kwargs(C, {"on": "false"})
Traceback (most recent call last):
...
ValueError: C.on must be true or false, got 'false' (str)
"""

from __future__ import annotations

import dataclasses
import json
import numbers
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["checked_kwargs", "checked_value", "read_format_json", "read_toml"]


def read_toml(path: str | Path, *, what: str, error: type[Exception]) -> dict[str, Any]:
    """The table of a TOML file; errors name the file.

    ``what`` names the kind of file (e.g. ``"scenario"``); ``FileNotFoundError`` for a missing
    file, ``error`` (the caller's exception class) for one that is not valid TOML.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what} file not found: {p}")
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{p}: not valid TOML: {exc}") from None


def read_format_json(path: str | Path, *, fmt: str, what: str, remedy: str) -> dict[str, Any]:
    """The JSON object of a file whose ``"format"`` must be ``fmt``; errors name the file.

    ``what`` names the kind of file in the messages (e.g. ``"calibration"``), ``remedy`` says how
    to write a good one. Raises ``FileNotFoundError`` for a missing file and ``ValueError`` for a
    file that is not JSON or not of the format.
    """
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{p}: no such {what} file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: not a JSON {what} file ({exc})") from None
    if not isinstance(d, dict) or d.get("format") != fmt:
        found = d.get("format") if isinstance(d, dict) else None
        raise ValueError(f"{p}: not a {fmt} file (format {found!r}); {remedy}")
    return d


def _describe(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


def checked_value(value: Any, hint: Any, where: str) -> Any:
    """``value`` checked against the annotation ``hint`` (module docstring); ``where`` names it."""
    origin = typing.get_origin(hint)
    if hint is Any or hint is object:
        return value
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return checked_value(value, option, where)
            except (TypeError, ValueError) as exc:
                errors.append(str(exc))
        names = " or ".join("null" if o is type(None) else getattr(o, "__name__", str(o)) for o in options)
        raise ValueError(f"{where} must be {names}, got {_describe(value)}")
    if origin is typing.Literal:
        if value not in typing.get_args(hint):
            raise ValueError(f"{where} must be one of {typing.get_args(hint)}, got {_describe(value)}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be true or false, got {_describe(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{where} must be an integer, got {_describe(value)}")
        return int(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"{where} must be a number, got {_describe(value)}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{where} must be a string, got {_describe(value)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where} must be a list, got {_describe(value)}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(checked_value(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if args and len(value) != len(args):
            raise ValueError(f"{where} must hold {len(args)} items, got {len(value)}: {value!r}")
        if not args:
            return tuple(value)
        return tuple(checked_value(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        if not isinstance(value, Mapping):
            raise ValueError(f"{where} must be a table of {hint.__name__} keys, got {_describe(value)}")
        reader = getattr(hint, "from_dict", None)
        return reader(value) if reader is not None else hint(**checked_kwargs(hint, value))
    return value  # other annotations (arrays, callables) are the constructor's to check


def checked_kwargs(cls: type, d: Mapping[str, Any]) -> dict[str, Any]:
    """Constructor keywords of dataclass ``cls`` from the saved dictionary ``d`` (module docstring)."""
    if not isinstance(d, Mapping):
        raise ValueError(f"{cls.__name__} must be read from a table (dict) of keys, got {_describe(d)}")
    init_fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = set(d) - set(init_fields)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys {sorted(unknown)}; allowed: {sorted(init_fields)}")
    missing = [n for n, f in init_fields.items() if n not in d and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ValueError(f"{cls.__name__} is missing the keys {missing}")
    hints = typing.get_type_hints(cls)
    return {name: checked_value(value, hints.get(name, Any), f"{cls.__name__}.{name}") for name, value in d.items()}
