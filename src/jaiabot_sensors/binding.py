"""The settings binder: a mapping onto the settings dataclasses, and back.

Every settings class (:class:`~jaiabot_sensors.settings.EngineSettings`,
:class:`~jaiabot_sensors.processing.ProcessingSettings`, the QC and science
settings) is a frozen dataclass whose fields, with their types and defaults,
*are* the schema, and whose ``__post_init__`` checks the ranges, so that a
library user building one in code gets the same refusals as a file. This
module is the one way a mapping of plain values becomes such an object:

* :func:`bind` takes a mapping (a TOML table, a capture's JSON object) and a
  class, refuses an unknown key, coerces each value to its field's type
  (booleans are not numbers, numbers are finite, arrays have their length,
  tables nest), lets the class check the ranges, and raises one error type,
  :class:`SettingsError`, whose key is the full dotted key of the value it
  refused (``"sensors.TSYS01__SENSOR.sample_rate"``);
* :func:`unbind` is its inverse: ``bind(cls, unbind(obj)) == obj``.

Two spellings share these rules. ``"toml"`` is the configuration file's: a
sensor is its enum name (``"TURNER__C_FLUOR/2"``), and a field can be left
out of its table (``table=False`` in the field's metadata) when the file
spells it elsewhere (the analyte names sit in the sensors' tables).
``"json"`` is the capture's: a sensor is ``[sensor, instance]``, a mapping
keyed by a compound key is a list of rows (key parts, then the value), None
is ``null``, and a field with ``capture=False`` is not written.

A type with a spelling of its own (:class:`~jaiabot_sensors.settings.SensorKey`)
provides ``from_setting(value, form)`` (raising ValueError with the message)
and ``to_setting(form)``; this module knows no settings class by name and
imports none, so every settings module can use it.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar

from jaiabot_sensors._text import MAX_SHOWN, shown

__all__ = [
    "Form",
    "SettingsError",
    "bind",
    "bind_value",
    "expected",
    "field_info",
    "fields",
    "quote_key",
    "setting",
    "unbind",
]

#: The two spellings of a settings mapping: the configuration file's and the capture's.
Form = Literal["toml", "json"]

_T = TypeVar("_T")
_UNSET: Any = object()


class SettingsError(ValueError):
    """A settings value that cannot be used.

    Attributes:
        key: the full dotted key (``"sensors.TSYS01__SENSOR.sample_rate"``,
            ``"link.discovery_backoff[1]"``), or ``""`` for the document as
            a whole (a file that is not TOML).
        message: what is wrong, in words (what was expected, what was found).
        path: the file, when there is one.
    """

    def __init__(self, key: str, message: str, *, path: Path | None = None) -> None:
        self.key = key
        self.message = message
        self.path = path
        where = f"{path}: " if path is not None else ""
        what = f"{key}: " if key else ""
        super().__init__(f"{where}{what}{message}")

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild, (self.key, self.message, self.path))

    def in_file(self, path: Path | None) -> SettingsError:
        """The same error, naming the file it was read from."""
        if path is None or self.path is not None:
            return self
        return SettingsError(self.key, self.message, path=path)


def _rebuild(key: str, message: str, path: Path | None) -> SettingsError:
    return SettingsError(key, message, path=path)


def expected(key: str, what: str, got: object = _UNSET) -> SettingsError:
    """``key: expected <what>, got <value quoted bounded>``."""
    # The value is quoted bounded: a 100 KB string or an array nested
    # hundreds deep must not bury (or break) the message.
    return SettingsError(key, f"expected {what}" + ("" if got is _UNSET else f", got {shown(got)}"))


def quote_key(name: str) -> str:
    """A key from a document as it goes into a dotted key: bare, quoted, or bounded."""
    bare = name.replace("_", "").replace("-", "").isalnum()
    if bare and name.isascii() and len(name) <= MAX_SHOWN:
        return name
    if name.isprintable() and len(name) <= MAX_SHOWN:
        return f'"{name}"'
    return shown(name)  # bounded, control characters escaped


def _join(where: str, name: str) -> str:
    name = quote_key(name)
    return f"{where}.{name}" if where else name


# --------------------------------------------------------------------------- schema


def setting(
    default: Any = dataclasses.MISSING,
    *,
    default_factory: Any = dataclasses.MISSING,
    doc: str,
    unit: str = "",
    limits: str = "",
    table: bool = True,
    capture: bool = True,
    example: Any = None,
) -> Any:
    """A settings field with its line of the schema.

    ``doc`` says what the key sets, ``unit`` its unit, ``limits`` what the
    class's checks accept (in words: ``"1..100"``, ``"> 0"``); the
    configuration's reference (:func:`jaiabot_sensors.config.schema`) is
    drawn from them and the defaults, and nowhere else. ``table=False``: the
    file spells the field elsewhere; ``capture=False``: a capture does not
    keep it; ``example``: a value to show for a key whose default is None.
    """
    metadata = {
        "doc": doc,
        "unit": unit,
        "limits": limits,
        "table": table,
        "capture": capture,
        "example": example,
    }
    return dataclasses.field(default=default, default_factory=default_factory, metadata=metadata)


def field_info(cls: type, name: str) -> Mapping[str, Any]:
    """The schema metadata of one field (:func:`setting`): doc, unit, limits, ..."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f.metadata
    raise KeyError(f"{cls.__name__} has no field {name!r}")


def fields(cls: type, form: Form = "toml") -> dict[str, Any]:
    """The keys of ``cls``'s table in spelling ``form``: field name -> type hint."""
    return dict(_fields(cls, form))


# (class, form) -> its table's fields; read once a class (type hints are dear).
_FIELDS: dict[tuple[type, str], dict[str, Any]] = {}


def _fields(cls: type, form: Form) -> dict[str, Any]:
    found = _FIELDS.get((cls, form))
    if found is None:
        hints = typing.get_type_hints(cls)
        skip = "table" if form == "toml" else "capture"
        found = _FIELDS[cls, form] = {
            f.name: hints[f.name]
            for f in dataclasses.fields(cls)
            if f.init and f.metadata.get(skip, True)
        }
    return found


def _required(cls: type) -> tuple[str, ...]:
    return tuple(
        f.name
        for f in dataclasses.fields(cls)
        if f.init and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )


def _optional(hint: Any) -> Any | None:
    """``X`` for ``X | None``, else None."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if type(None) in args:
            (inner,) = (a for a in args if a is not type(None))
            return inner
    return None


# --------------------------------------------------------------------------- bind


def bind(
    cls: type[_T],
    data: object,
    *,
    key: str = "",
    form: Form = "toml",
    start: _T | None = None,
) -> _T:
    """``cls`` built from ``data``, a mapping of its fields in spelling ``form``.

    A field left out keeps its value in ``start`` (default: the class's
    default). ``key`` is the dotted key of ``data`` itself, the prefix of
    every key an error names.

    Raises:
        SettingsError: ``data`` is not a mapping, a key is unknown or
            missing, a value has the wrong type, or the class's own checks
            refuse it (the error names the value's key when one value alone
            is refused, else the table's).
    """
    if not isinstance(data, Mapping):
        raise expected(key, "a table", data)
    fields = _fields(cls, form)
    for name in data:
        if name not in fields:
            if form == "json":
                raise SettingsError(
                    _join(key, str(name)),
                    f"unknown {cls.__name__} field; the fields are " + ", ".join(fields),
                )
            raise expected(
                _join(key, str(name)), f"one of the keys {', '.join(fields)} (unknown key)"
            )
    changes = {
        name: _value(value, fields[name], _join(key, name), form) for name, value in data.items()
    }
    if start is None:
        for name in _required(cls):
            if name not in changes:
                raise SettingsError(_join(key, name), "missing")
    return _construct(cls, key, start, changes)


def bind_value(hint: Any, value: object, *, key: str, form: Form = "toml") -> Any:
    """One value coerced to the type ``hint`` by :func:`bind`'s rules (for a
    table whose shape is not a dataclass's, such as ``[processing.ranges]``).

    Raises:
        SettingsError: naming ``key`` (or an item of it, ``key[1]``).
    """
    return _value(value, hint, key, form)


def _construct(cls: type[_T], key: str, start: _T | None, changes: dict[str, Any]) -> _T:
    try:
        if start is None:
            return cls(**changes)
        return dataclasses.replace(start, **changes)  # type: ignore[type-var]
    except (TypeError, ValueError) as exc:
        error = exc
    # The class's own checks refused it (a range, a combination): name the
    # key whose value alone is refused, else the table. The checks name the
    # field first ("silence_timeout must be >= 1.5 s"), which settles it
    # even when the value is only refused beside another.
    first = str(error).partition(" ")[0]
    if first in changes:
        raise SettingsError(_join(key, first), str(error)) from None
    base = start
    if base is None:
        try:
            base = cls()
        except (TypeError, ValueError):
            base = None
    if base is not None:
        for name, value in changes.items():
            refusal = _refused(base, name, value)
            if refusal is None:
                continue
            if isinstance(value, Mapping):
                # A table of entries (attributes): name the entry refused.
                for entry, item in value.items():
                    if _refused(base, name, {entry: item}) is not None:
                        raise SettingsError(_join(_join(key, name), str(entry)), refusal) from None
            raise SettingsError(_join(key, name), refusal) from None
    raise SettingsError(key, str(error)) from None


def _refused(base: object, name: str, value: object) -> str | None:
    try:
        dataclasses.replace(base, **{name: value})  # type: ignore[type-var]
    except (TypeError, ValueError) as exc:
        return str(exc)
    return None


def _value(value: object, hint: Any, key: str, form: Form) -> Any:
    """``value`` coerced to ``hint``, or a SettingsError naming ``key``."""
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise expected(key, "true or false", value)
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise expected(key, "an integer", value)
    if hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
            return float(value)
        raise expected(key, "a finite number", value)
    if hint is str:
        if isinstance(value, str):
            return value
        raise expected(key, "a string", value)
    if (inner := _optional(hint)) is not None:
        # TOML has no null: an optional key is simply left out there.
        return None if value is None and form == "json" else _value(value, inner, key, form)
    from_setting = getattr(hint, "from_setting", None)
    if from_setting is not None:
        try:
            return from_setting(value, form)
        except ValueError as exc:
            raise SettingsError(key, str(exc)) from None
    if dataclasses.is_dataclass(hint):
        return bind(typing.cast(type, hint), value, key=key, form=form)
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise expected(key, "an array", value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_value(v, args[0], f"{key}[{i}]", form) for i, v in enumerate(value))
        if len(value) != len(args):
            raise expected(key, f"an array of {len(args)} values", value)
        return tuple(
            _value(v, a, f"{key}[{i}]", form)
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin in (Mapping, dict):
        return _mapping(value, args[0], args[1], key, form)
    raise TypeError(f"settings: no rule for {hint!r} ({key})")  # pragma: no cover - our bug


def _compound(hint: Any) -> bool:
    return typing.get_origin(hint) is tuple or hasattr(hint, "_fields")


def _mapping(value: object, key_hint: Any, value_hint: Any, key: str, form: Form) -> dict[Any, Any]:
    if form == "json" and _compound(key_hint):
        return dict(_rows(value, key_hint, value_hint, key))
    if not isinstance(value, Mapping):
        raise expected(key, "a table", value)
    out: dict[Any, Any] = {}
    for name, item in value.items():
        where = _join(key, str(name))
        if key_hint is int:
            # A JSON object's and a TOML table's keys are strings.
            if not (isinstance(name, str) and name.isascii() and name.lstrip("-").isdigit()):
                raise expected(where, "an integer key", name)
            k: Any = int(name)
        else:
            k = _value(name, key_hint, where, form)
        out[k] = _value(item, value_hint, where, form)
    return out


def _rows(value: object, key_hint: Any, value_hint: Any, key: str) -> Any:
    """A JSON list of rows: the key's parts, then the value's (an object: its fields)."""
    if not isinstance(value, list):
        raise expected(key, "an array of rows", value)
    parts = _parts(key_hint)
    for i, row in enumerate(value):
        where = f"{key}[{i}]"
        if dataclasses.is_dataclass(value_hint):
            if not isinstance(row, Mapping):
                raise expected(where, "an object", row)
            names = [n for n, _ in parts]
            head = [row.get(n, _UNSET) for n in names]
            if _UNSET in head:
                raise SettingsError(where, f"expected the key fields {', '.join(names)}")
            rest = {n: v for n, v in row.items() if n not in names}
            yield (
                _key(key_hint, head, parts, where),
                bind(typing.cast(type, value_hint), rest, key=where, form="json"),
            )
            continue
        inner = _optional(value_hint)
        width = len(typing.get_args(inner if inner is not None else value_hint))
        if not isinstance(row, list) or len(row) != len(parts) + width:
            raise expected(where, f"an array of {len(parts) + width} values", row)
        head, tail = row[: len(parts)], row[len(parts) :]
        k = _key(key_hint, head, parts, where)
        if inner is not None and all(v is None for v in tail):
            yield k, None
        else:
            yield k, _value(tail, inner if inner is not None else value_hint, where, "json")


def _parts(key_hint: Any) -> list[tuple[str, Any]]:
    if hasattr(key_hint, "_fields"):
        hints = typing.get_type_hints(key_hint)
        return [(n, hints[n]) for n in key_hint._fields]
    return [(str(i), a) for i, a in enumerate(typing.get_args(key_hint))]


def _key(key_hint: Any, head: list[Any], parts: list[tuple[str, Any]], where: str) -> Any:
    values = [_value(v, h, f"{where}.{n}", "json") for v, (n, h) in zip(head, parts, strict=True)]
    if hasattr(key_hint, "_fields"):
        try:
            return key_hint.from_setting(values, "json")
        except ValueError as exc:
            raise SettingsError(where, str(exc)) from None
    return tuple(values)


# --------------------------------------------------------------------------- unbind


def unbind(obj: Any, *, form: Form = "json") -> dict[str, Any]:
    """The mapping :func:`bind` reads back into an object equal to ``obj``.

    Floats stay floats (JSON writes them as ``repr``: they read back bit for
    bit); rows of a compound-keyed mapping are sorted by key.

    Raises:
        TypeError: a field holds a value this spelling cannot write.
    """
    cls = type(obj)
    # TOML has no null: a None left out reads back as the field's default,
    # so only a field whose default is None can be None there.
    unset = {f.name for f in dataclasses.fields(obj) if f.default is None} if form == "toml" else ()
    return {
        name: _plain(getattr(obj, name), hint, f"{cls.__name__}.{name}", form)
        for name, hint in _fields(cls, form).items()
        if not (name in unset and getattr(obj, name) is None)
    }


def _plain(value: Any, hint: Any, where: str, form: Form) -> Any:
    if value is None:
        if form == "json":
            return None
        raise TypeError(f"{where}: TOML has no null (leave the key out)")
    if hint in (bool, int, str):
        return value
    if hint is float:
        return float(value)
    if (inner := _optional(hint)) is not None:
        return _plain(value, inner, where, form)
    if hasattr(value, "to_setting"):
        return value.to_setting(form)
    if dataclasses.is_dataclass(value):
        return unbind(value, form=form)
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return [_plain(v, args[0], where, form) for v in value]
        return [_plain(v, a, where, form) for v, a in zip(value, args, strict=True)]
    if origin in (Mapping, dict):
        key_hint, value_hint = args
        if form == "json" and _compound(key_hint):
            return [_row(k, v, key_hint, value_hint, where) for k, v in sorted(value.items())]
        return {
            str(k.to_setting(form) if hasattr(k, "to_setting") else k): _plain(
                v, value_hint, where, form
            )
            for k, v in sorted(value.items())
        }
    raise TypeError(f"{where}: no {form} spelling for {value!r}")


def _row(k: Any, v: Any, key_hint: Any, value_hint: Any, where: str) -> Any:
    head = list(k)
    if dataclasses.is_dataclass(value_hint):
        names = [n for n, _ in _parts(key_hint)]
        return {**dict(zip(names, head, strict=True)), **unbind(v, form="json")}
    inner = _optional(value_hint)
    if v is None:
        return [*head, *([None] * len(typing.get_args(inner)))]
    return [*head, *_plain(v, inner if inner is not None else value_hint, where, "json")]
