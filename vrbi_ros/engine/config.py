"""YAML configuration loaded into frozen dataclasses, validated at the door.

Every configurable quantity is a field of a frozen dataclass declared with
:func:`param`, which records its unit and its admissible range.  :func:`load`
reads a YAML file into such a dataclass (nested dataclasses map to nested YAML
mappings); an unknown key, a missing key without a default, a value of the wrong
type, a NaN or an out-of-range value raises :class:`ConfigError` naming the key
and the file.  Nothing is half-loaded: either the whole object is returned or
an error is raised.

Example
-------
>>> @dataclasses.dataclass(frozen=True)
... class Rail:
...     young_modulus: float = param(unit="Pa", gt=0.0)
>>> from_mapping(Rail, {"young_modulus": 2.1e11}, source="<doc>")
Rail(young_modulus=210000000000.0)
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path
from typing import Any, Mapping

import yaml

__all__ = ["ConfigError", "param", "from_mapping", "load", "read_yaml", "to_mapping", "describe"]


class ConfigError(ValueError):
    """A configuration value is wrong; the message names the file and the key."""


def param(
    default: Any = dataclasses.MISSING,
    *,
    unit: str = "",
    doc: str = "",
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple | None = None,
) -> Any:
    """A dataclass field with a unit and an admissible range.

    Parameters
    ----------
    default : any, optional
        Default value; without it the key is required.
    unit : str
        Unit of the value as written in the file, e.g. ``"kg/m"``; ``""`` for
        dimensionless quantities.
    doc : str
        One line saying what the quantity is.
    gt, ge, lt, le : float, optional
        Strict / non-strict lower and upper bounds.
    choices : tuple, optional
        The admissible values of a string field.
    """
    meta = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda d=default: type(d)(d), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _where(source: str, key: str) -> str:
    return f"{source}: key '{key}'"


def _check_number(value: Any, f: dataclasses.Field, source: str, key: str, kind: type) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        # YAML reads "1e5" (no dot) as a string; accept numeric strings explicitly.
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{_where(source, key)}: expected a number, got {value!r}") from None
        else:
            raise ConfigError(f"{_where(source, key)}: expected a number, got {value!r}")
    if kind is int:
        if float(value) != int(value):
            raise ConfigError(f"{_where(source, key)}: expected an integer, got {value!r}")
        value = int(value)
    else:
        value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{_where(source, key)}: expected a finite number, got {value!r}")
    m = f.metadata
    unit = f" [{m.get('unit')}]" if m.get("unit") else ""
    for bound, op, text in (("gt", lambda a, b: a > b, ">"), ("ge", lambda a, b: a >= b, ">="),
                            ("lt", lambda a, b: a < b, "<"), ("le", lambda a, b: a <= b, "<=")):
        b = m.get(bound)
        if b is not None and not op(value, b):
            raise ConfigError(f"{_where(source, key)}: value {value!r}{unit} out of range, must be {text} {b}")
    return value


def _convert(value: Any, tp: Any, f: dataclasses.Field, source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{_where(source, key)}: expected a mapping of {tp.__name__} fields, got {value!r}")
        return from_mapping(tp, value, source=source, prefix=key + ".")
    if tp is float or tp is int:
        return _check_number(value, f, source, key, tp)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{_where(source, key)}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{_where(source, key)}: expected a string, got {value!r}")
        choices = f.metadata.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{_where(source, key)}: {value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{_where(source, key)}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f, source, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{_where(source, key)}: expected a list of {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, f, source, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, args[0], f, source, key)
    raise TypeError(f"unsupported config field type {tp!r} for {key}")


def from_mapping(cls: type, mapping: Mapping[str, Any], *, source: str = "<config>", prefix: str = "") -> Any:
    """Build the frozen dataclass ``cls`` from a mapping, validating every key.

    Raises
    ------
    ConfigError
        Naming ``source`` and the dotted key for an unknown key, a missing
        required key, a wrong type or an out-of-range value.
    """
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{source}: expected a mapping for '{prefix.rstrip('.') or cls.__name__}', got {mapping!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in mapping if k not in fields]
    if unknown:
        known = ", ".join(sorted(fields))
        raise ConfigError(f"{_where(source, prefix + str(unknown[0]))}: unknown key (known keys: {known})")
    kwargs = {}
    for name, f in fields.items():
        key = prefix + name
        if name not in mapping:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{_where(source, key)}: missing required key")
            continue
        kwargs[name] = _convert(mapping[name], hints[name], f, source, key)
    try:
        obj = cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:  # __post_init__ cross-field checks
        raise ConfigError(f"{source}: {prefix.rstrip('.') or cls.__name__}: {exc}") from None
    return obj


#: PyYAML's safe loader, in C (libyaml) where PyYAML was built with it: the same documents, the
#: configurations of a run read in ~2 ms instead of ~25 ms
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def parse_yaml(text: str) -> Any:
    """``yaml.safe_load(text)`` with the C loader where there is one (raises yaml.YAMLError)."""
    return yaml.load(text, Loader=_SAFE_LOADER)


def read_yaml(path: str | Path) -> Any:
    """The YAML document of ``path`` (an empty file gives ``{}``); ConfigError naming the file
    if it cannot be read or is not valid YAML."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read configuration: {exc.strerror}") from None
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    return {} if data is None else data


def load(cls: type, path: str | Path, *, section: str | None = None) -> Any:
    """Load ``cls`` from the YAML file ``path`` (optionally from one top-level ``section``)."""
    path = Path(path)
    data = read_yaml(path)
    if section is not None:
        if not isinstance(data, Mapping) or section not in data:
            raise ConfigError(f"{path}: missing top-level section '{section}'")
        data = data[section]
    return from_mapping(cls, data, source=str(path))


def to_mapping(obj: Any) -> dict:
    """The plain-dict form of a config dataclass (for JSON summaries and round trips)."""
    return dataclasses.asdict(obj)


def describe(cls: type, prefix: str = "") -> list[tuple[str, str, str]]:
    """(key, unit, doc) of every field of ``cls``, recursively: the documentation table."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows.extend(describe(tp, prefix + f.name + "."))
        else:
            rows.append((prefix + f.name, f.metadata.get("unit", ""), f.metadata.get("doc", "")))
    return rows
