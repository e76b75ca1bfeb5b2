"""A scene field's rule (type, range, choices, words it also accepts) and the check of one
value against it, with the base class of the scene's sections (`compare.base.scene`).

A value that breaks its rule raises `SceneError` naming the field, the value and what is
allowed. Nothing is coerced silently: an integer is accepted where a float is expected, since
that loses nothing; nothing else is.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import field
from typing import Any, Mapping

from compare.base.errors import UsageError

__all__ = ["SceneError", "Section", "allowed_text", "check_value", "spec"]


class SceneError(UsageError):
    """A scene value, key or file is not allowed; the message names the field."""


def spec(default, *, kind, lo=None, hi=None, lo_open=False, hi_open=False, choices=None,
         optional=False, words=None, doc=""):
    """A dataclass field carrying its validation rule in metadata.

    words: strings a numeric field also accepts in place of a number (e.g. ("auto",) for
    a value the model chooses itself)."""
    meta = dict(kind=kind, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices,
                optional=optional, words=tuple(words) if words else None, doc=doc)
    return field(default=default, metadata=meta)


def allowed_text(meta) -> str:
    words = meta.get("words")
    if words:
        return " or ".join(repr(w) for w in words) + " or " + allowed_text({**meta, "words": None})
    kind = meta["kind"]
    if meta["choices"] is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    if kind == "bool":
        return "true or false"
    lo, hi = meta["lo"], meta["hi"]
    noun = "an integer" if kind == "int" else "a finite number"
    if lo is None and hi is None:
        return noun
    left = "(" if meta["lo_open"] else "["
    right = ")" if meta["hi_open"] else "]"
    lo_s = "-inf" if lo is None else repr(lo)
    hi_s = "inf" if hi is None else repr(hi)
    if lo is None:
        left = "("
    if hi is None:
        right = ")"
    return f"{noun} in {left}{lo_s}, {hi_s}{right}"


def check_value(path: str, value: Any, meta) -> Any:
    """Validate one value against its field rule; returns the value (int -> float only)."""
    kind = meta["kind"]
    allowed = allowed_text(meta)
    if value is None:
        if meta["optional"]:
            return None
        raise SceneError(f"{path} = None is not allowed: must be {allowed}")
    if kind == "bool":
        if not isinstance(value, bool):
            raise SceneError(f"{path} = {value!r} has the wrong type: must be {allowed}")
        return value
    words = meta.get("words")
    if words and isinstance(value, str):
        if value not in words:
            raise SceneError(f"{path} = {value!r} is unknown: must be {allowed}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise SceneError(f"{path} = {value!r} has the wrong type: must be {allowed}")
        if meta["choices"] is not None and value not in meta["choices"]:
            raise SceneError(f"{path} = {value!r} is unknown: must be {allowed}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{path} = {value!r} has the wrong type: must be {allowed}")
    if kind == "int":
        if not isinstance(value, int):
            raise SceneError(f"{path} = {value!r} has the wrong type: must be {allowed} "
                             f"(write it without a decimal point or exponent)")
    else:
        if not math.isfinite(value):
            raise SceneError(f"{path} = {value!r} is not finite: must be {allowed}")
        value = float(value)
    lo, hi = meta["lo"], meta["hi"]
    if lo is not None and (value < lo or (meta["lo_open"] and value == lo)):
        raise SceneError(f"{path} = {value!r} is out of range: must be {allowed}")
    if hi is not None and (value > hi or (meta["hi_open"] and value == hi)):
        raise SceneError(f"{path} = {value!r} is out of range: must be {allowed}")
    return value


class Section:
    """Validation and (de)serialisation shared by every section dataclass."""

    _name = ""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            checked = check_value(f"{self._name}.{f.name}", getattr(self, f.name), f.metadata)
            object.__setattr__(self, f.name, checked)
        self._check_relations()

    def _check_relations(self):
        pass

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]):
        if not isinstance(data, Mapping):
            raise SceneError(f"[{cls._name}] must be a table of keys, not {data!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise SceneError(f"{cls._name}.{unknown[0]} is an unknown key: "
                             f"[{cls._name}] allows " + ", ".join(sorted(names)))
        return cls(**dict(data))

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
