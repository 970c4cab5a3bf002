"""Typed config sections: dataclasses that check a plain mapping once and say what is wrong.

A recipe's hydra config is a tree of mappings; each section has a frozen
dataclass here whose annotations give the types and whose :func:`option`
metadata gives the bounds and choices. :func:`parse` turns a mapping (a
hydra ``DictConfig``, a dict or an already parsed instance) into the
dataclass, and collects every problem of the whole tree into one
:class:`ConfigError` before anything is built, each naming the key, what is
valid and the value it got, e.g.::

    algo.agent.lr must be > 0; got -1
    train has unknown keys ['totl_frames']; valid keys: [...]
    collector.kind must be one of ('single', 'multi', 'ray'); got 'threads'

Supported annotations: ``bool``, ``int``, ``float`` (ints accepted; finite),
``str``, ``Any``, ``dict`` / ``dict[K, V]``, ``tuple[X, ...]`` and fixed
``tuple[X, Y]`` (lists accepted), unions (``X | None``: ``null`` is allowed)
and nested config dataclasses. A null option whose default is null means the
library's default; :func:`as_plain` leaves it out. What one field cannot say
alone (a key that another key makes wrong) a dataclass says in a
``checks(self, at)`` method: it yields messages, naming keys with ``at(key)``
(their dotted name in the whole config); it runs once its fields are valid.
"""
from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from omegaconf import Container, OmegaConf

T = TypeVar("T")

#: omegaconf's marker of a value the user must give (``key: ???``).
MANDATORY = "???"


class ConfigError(ValueError):
    """A config with invalid values; :attr:`problems` lists each one (key, what is valid, what it got)."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        if len(self.problems) == 1:
            text = self.problems[0]
        else:
            text = f"{len(self.problems)} config problems:\n" + "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(text)


def option(default: Any = dataclasses.MISSING, *, gt=None, ge=None, lt=None, le=None, choices=None,
           nonempty: bool = False):
    """A dataclass field with bounds (``gt``/``ge``/``lt``/``le``), ``choices`` or ``nonempty`` (for lists).

    Bounds apply to a number, or to every number of a list. Without a
    ``default`` the key is required; a list default is given as a tuple.
    """
    meta = {k: v for k, v in dict(gt=gt, ge=ge, lt=lt, le=le, choices=choices).items() if v is not None}
    if nonempty:
        meta["nonempty"] = True
    if isinstance(default, dict):  # a fresh dict per instance
        return dataclasses.field(default_factory=lambda: dict(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def section(factory):
    """A nested section's field whose default is ``factory()`` (its own defaults)."""
    return dataclasses.field(default_factory=factory)


def parse(schema: type[T], data: Any, path: str = "") -> T:
    """``data`` as a ``schema`` instance; a :class:`ConfigError` listing every problem otherwise.

    Args:
        schema: a config dataclass of this module's kind.
        data: a mapping (hydra ``DictConfig``, dict) or a ``schema`` instance (returned as is).
        path: the dotted name of ``data`` in the whole config (``"env"``, ``"algo.agent"``), for messages.
    """
    if isinstance(data, schema):
        return data
    problems: list[str] = []
    out = _parse_section(schema, to_plain(data), path, problems)
    if problems:
        raise ConfigError(problems)
    return out


def to_plain(data: Any) -> Any:
    """A hydra ``DictConfig``/``ListConfig`` as plain containers (interpolations resolved); anything else as is."""
    if isinstance(data, Container):
        return OmegaConf.to_container(data, resolve=True, throw_on_missing=False)
    return data


def as_plain(obj: Any) -> Any:
    """A parsed config as plain python containers (dicts, lists), e.g. for a checkpoint, JSON or a factory.

    A field left at a null default is left out (absent and null mean the same: the default).
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if value is None and f.default is None:
                continue
            out[f.name] = as_plain(value)
        return out
    if isinstance(obj, Mapping):
        return {k: as_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [as_plain(v) for v in obj]
    return obj


def dotted(path: str, key) -> str:
    """``path.key`` (``key`` alone at the top, ``path[i]`` for a list index)."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


# ---------------------------------------------------------------- sections
def _parse_section(schema, data, path, problems):
    if isinstance(data, schema):
        return data
    names = [f.name for f in dataclasses.fields(schema)]
    if not isinstance(data, Mapping):
        problems.append(f"{path or 'the config'} must be a mapping with keys {names}; got {data!r}")
        return None
    start = len(problems)
    unknown = sorted(str(k) for k in data if k not in names)
    if unknown:
        problems.append(f"{path or 'the config'} has unknown keys {unknown}; valid keys: {sorted(names)}")
    hints = typing.get_type_hints(schema)
    values = {}
    for f in dataclasses.fields(schema):
        key = dotted(path, f.name)
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if f.name not in data or data[f.name] == MANDATORY:
            if required:
                problems.append(f"{path or 'the config'} needs a {f.name!r} ({_describe(hints[f.name], f.metadata)})")
            continue
        values[f.name] = _parse_value(hints[f.name], data[f.name], key, f.metadata, problems)
    if len(problems) > start:
        return None
    obj = schema(**values)
    checks = getattr(obj, "checks", None)  # what one field cannot say alone: messages, keys named by at(key)
    if checks is not None:
        problems.extend(checks(lambda name: dotted(path, name) if name else (path or "the config")))
    return obj if len(problems) == start else None


# ------------------------------------------------------------------ values
def _is_section(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _union_args(tp):
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        return typing.get_args(tp)
    return None


def _parse_value(tp, value, key, meta, problems):
    """``value`` checked against the annotation ``tp`` and the field's ``meta``; problems appended."""
    members = _union_args(tp)
    if members is not None:
        if value is None and type(None) in members:
            return None
        others = [m for m in members if m is not type(None)]
        if len(others) == 1:  # X | None: X's own message ('must be > 0', not 'must be a number > 0 or null')
            return _parse_value(others[0], value, key, meta, problems)
        for member in others:
            trial: list[str] = []
            out = _parse_value(member, value, key, meta, trial)
            if not trial:
                return out
        problems.append(f"{key} must be {_describe(tp, meta)}; got {value!r}")
        return None
    if _is_section(tp):
        return _parse_section(tp, value, key, problems)
    origin = typing.get_origin(tp) or tp
    if origin is tuple:
        return _parse_list(tp, value, key, meta, problems)
    if origin in (dict, Mapping):
        return _parse_mapping(tp, value, key, meta, problems)
    if tp is Any:
        return value
    if not _has_type(tp, value):
        problems.append(f"{key} must be {_describe(tp, meta)}; got {value!r}")
        return None
    why = _out_of_bounds(value, meta)
    if why:
        problems.append(f"{key} must be {why}; got {value!r}")
        return None
    return float(value) if tp is float else value


def _has_type(tp, value) -> bool:
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if tp is str:
        return isinstance(value, str)
    raise TypeError(f"config annotation {tp!r} is not supported")  # a schema bug, not a user error


def _parse_list(tp, value, key, meta, problems):
    args = typing.get_args(tp)
    if not isinstance(value, (list, tuple)):
        problems.append(f"{key} must be {_describe(tp, meta)}; got {value!r}")
        return None
    if len(args) == 2 and args[1] is Ellipsis:
        items = [args[0]] * len(value)
        if meta.get("nonempty") and not value:
            problems.append(f"{key} must be {_describe(tp, meta)}; got {list(value)!r}")
            return None
    else:
        items = list(args)
        if len(value) != len(items):
            problems.append(f"{key} must be {_describe(tp, meta)}; got {list(value)!r}")
            return None
    start = len(problems)
    out = tuple(_parse_value(t, v, dotted(key, i), meta, problems) for i, (t, v) in enumerate(zip(items, value)))
    return out if len(problems) == start else None


def _parse_mapping(tp, value, key, meta, problems):
    if not isinstance(value, Mapping):
        problems.append(f"{key} must be {_describe(tp, meta)}; got {value!r}")
        return None
    args = typing.get_args(tp)
    if not args:
        return {k: as_plain(v) for k, v in value.items()}
    start = len(problems)
    out = {_parse_value(args[0], k, f"{key} key", {}, problems): _parse_value(args[1], v, dotted(key, k), meta, problems)
           for k, v in value.items()}
    return out if len(problems) == start else None


# ------------------------------------------------------------ descriptions
def _bounds(meta) -> str:
    """The numeric bounds of ``meta`` in words ('> 0', '>= 1', 'in (0, 1]'), '' without any."""
    lo = ("(", meta["gt"]) if "gt" in meta else ("[", meta["ge"]) if "ge" in meta else None
    hi = (")", meta["lt"]) if "lt" in meta else ("]", meta["le"]) if "le" in meta else None
    if lo and hi:
        return f"in {lo[0]}{lo[1]}, {hi[1]}{hi[0]}"
    if lo:
        return f"{'>' if lo[0] == '(' else '>='} {lo[1]}"
    if hi:
        return f"{'<' if hi[0] == ')' else '<='} {hi[1]}"
    return ""


def _choices(meta) -> str:
    return f"one of {tuple(meta['choices'])!r}"


def _out_of_bounds(value, meta) -> str:
    """'' when ``value`` meets the field's bounds (numbers) and choices (strings), else what is valid."""
    if isinstance(value, str):
        return "" if "choices" not in meta or value in tuple(meta["choices"]) else _choices(meta)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return ""
    ok = (("gt" not in meta or value > meta["gt"]) and ("ge" not in meta or value >= meta["ge"])
          and ("lt" not in meta or value < meta["lt"]) and ("le" not in meta or value <= meta["le"]))
    return "" if ok else _bounds(meta)


def _describe(tp, meta) -> str:
    """What ``tp`` with ``meta`` accepts, in words ('an int >= 1', 'null or a number > 0', ...)."""
    members = _union_args(tp)
    if members is not None:
        words = []
        for m in members:
            words += ["null"] if m is type(None) else ["true", "false"] if m is bool else [_describe(m, meta)]
        return " or ".join(words) if len(words) == 2 else ", ".join(words[:-1]) + ", or " + words[-1]
    if _is_section(tp):
        return f"a mapping with keys {[f.name for f in dataclasses.fields(tp)]}"
    origin = typing.get_origin(tp) or tp
    bounds = _bounds(meta)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a{' non-empty' if meta.get('nonempty') else ''} list, each {_describe(args[0], meta)}"
        return f"a list of {len(args)}, each {_describe(args[0], meta)}"
    if origin in (dict, Mapping):
        return "a mapping"
    if tp is str:
        return _choices(meta) if "choices" in meta else "a string"
    if tp in (int, float):
        return f"{'an int' if tp is int else 'a number'} {bounds}".strip()
    return {bool: "true or false"}.get(tp, "any value")

