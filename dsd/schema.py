"""The one reader of the project's YAML files (scenarios and sweeps), and the declared
keys of its simple sections.

:class:`Section` reads one mapping strictly: every error is a
:class:`~dsd.errors.ScenarioError` naming the file and the dotted key at fault; a key that is
never read is an "unknown key" error with a did-you-mean suggestion; numbers are range-checked
(NaN and infinities refused); booleans are ``true`` / ``false`` (or 0 / 1) everywhere; file
paths resolve relative to the file.

A section whose keys are plain values is *declared* once, on its dataclass: each field's
default is the dataclass's, and its type and range are in the field's metadata (:func:`num`,
:func:`whole`, :func:`one_of`, :func:`flag`). :func:`read_spec` reads such a section and
:func:`spec_schema` describes it as JSON Schema, from the same declaration.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from ._yaml import did_you_mean
from .errors import ScenarioError, file_problem

__all__ = [
    "REQUIRED",
    "Section",
    "field_schema",
    "flag",
    "kind_of",
    "num",
    "number",
    "number_schema",
    "one_of",
    "read_field",
    "read_spec",
    "short",
    "spec_schema",
    "whole",
]

_MISSING = object()
REQUIRED = _MISSING  # the default of a key that must be given


class Section:
    """Reads one mapping, remembering which keys were used."""

    def __init__(self, data: Any, file: Path | None, key: str) -> None:
        self.file = file
        self.key = key
        if not isinstance(data, dict):
            raise ScenarioError(
                f"must be a mapping, got {kind_of(data)}", file=file, key=key or None
            )
        for k in data:
            if not isinstance(k, str):
                at = f"{key}.{k!r}" if key else repr(k)
                raise ScenarioError(f"keys must be strings, got {k!r}", file=file, key=at)
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def _k(self, name: str) -> str:
        return f"{self.key}.{name}" if self.key else name

    def err(self, name: str, message: str) -> ScenarioError:
        return ScenarioError(message, file=self.file, key=self._k(name))

    def has(self, name: str) -> bool:
        self.used.add(name)
        return name in self.data

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        self.used.add(name)
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            import difflib

            close = difflib.get_close_matches(
                name, [k for k in self.data if k != name], n=1, cutoff=0.6
            )
            hint = f" (found unknown key '{close[0]}': did you mean '{name}'?)" if close else ""
            raise ScenarioError(f"missing required key{hint}", file=self.file, key=self._k(name))
        return default

    def section(self, name: str, *, required: bool = True) -> Section:
        val = self.raw(name, _MISSING if required else {})
        if val is None and not required:
            val = {}
        return Section(val, self.file, self._k(name))

    def number(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        integer: bool = False,
        allow_none: bool = False,
    ) -> Any:
        val = self.raw(name, default)
        if val is None and allow_none:
            return None
        return number(val, self.file, self._k(name), lo=lo, hi=hi, lo_open=lo_open, integer=integer)

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        """``true`` / ``false`` (or 0 / 1, the ROS map files' convention), in every file."""
        val = self.raw(name, default)
        if val in (0, 1) and not isinstance(val, float):
            return bool(val)
        raise self.err(name, f"must be true or false, got {val!r}")

    def choice(self, name: str, choices: tuple[str, ...], default: Any = _MISSING) -> str:
        val = self.raw(name, default)
        if not isinstance(val, str) or val not in choices:
            opts = ", ".join(repr(c) for c in choices)
            hint = did_you_mean(val, choices) if isinstance(val, str) else ""
            raise self.err(name, f"must be one of {opts}, got {val!r}{hint}")
        return val

    def string(self, name: str, default: Any = _MISSING, *, max_len: int = 200) -> str:
        val = self.raw(name, default)
        if not isinstance(val, str) or not val.strip() or len(val) > max_len:
            raise self.err(
                name,
                f"must be a non-empty string of at most {max_len} characters, got {short(val)}",
            )
        return val

    def path(self, name: str, default: Any = _MISSING, *, must_exist: bool = True) -> Path:
        val = self.raw(name, default)
        if not isinstance(val, str) or not val or "\x00" in val:
            raise self.err(name, f"must be a file path, got {short(val)}")
        base = self.file.parent if self.file is not None else Path.cwd()
        p = (base / val).resolve()
        bad = file_problem(p) if must_exist else None
        if bad:
            raise self.err(name, f"file {p} {bad}")
        return p

    def pair(self, val: Any, key: str, *, integer: bool = False) -> tuple[float, float]:
        if not isinstance(val, list | tuple) or len(val) != 2:
            raise ScenarioError(f"must be a pair [a, b], got {short(val)}", file=self.file, key=key)
        a = number(val[0], self.file, f"{key}[0]", integer=integer)
        b = number(val[1], self.file, f"{key}[1]", integer=integer)
        return (a, b)

    def done(self) -> None:
        extra = [k for k in self.data if k not in self.used]
        if extra:
            k = extra[0]
            hint = did_you_mean(k, sorted(self.used))
            shown = k if k.strip() and k.isprintable() else repr(k)  # '' or control characters
            raise ScenarioError(f"unknown key{hint}", file=self.file, key=self._k(shown))


def kind_of(v: Any) -> str:
    return "null" if v is None else type(v).__name__


def short(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def number(
    val: Any,
    file: Path | None,
    key: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    integer: bool = False,
) -> Any:
    if isinstance(val, bool) or not isinstance(val, int | float):
        raise ScenarioError(
            f"must be a number, got {kind_of(val)} {short(val)}", file=file, key=key
        )
    if isinstance(val, float) and not math.isfinite(val):
        raise ScenarioError(f"must be a finite number, got {val!r}", file=file, key=key)
    if integer:
        if isinstance(val, float):
            if not val.is_integer():
                raise ScenarioError(f"must be a whole number, got {val!r}", file=file, key=key)
            val = int(val)
    else:
        val = float(val)
    if abs(val) > 1e12:
        raise ScenarioError(f"is out of range ({val!r})", file=file, key=key)
    if lo is not None and (val < lo or (lo_open and val == lo)):
        rel = ">" if lo_open else ">="
        raise ScenarioError(f"must be {rel} {lo:g}, got {val!r}", file=file, key=key)
    if hi is not None and val > hi:
        raise ScenarioError(f"must be <= {hi:g}, got {val!r}", file=file, key=key)
    return val


# -- declared sections ----------------------------------------------------------------------
def num(
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    none: bool = False,
    help: str = "",
) -> dict[str, Any]:
    """Metadata of a number key (``none``: null is allowed, meaning "derive it")."""
    return {"key": ("number", {"lo": lo, "hi": hi, "lo_open": lo_open, "allow_none": none}, help)}


def whole(
    *, lo: int | None = None, hi: int | None = None, none: bool = False, help: str = ""
) -> dict[str, Any]:
    """Metadata of a whole-number key (``none``: null is allowed, meaning "derive it")."""
    return {"key": ("number", {"lo": lo, "hi": hi, "integer": True, "allow_none": none}, help)}


def one_of(*choices: str, help: str = "") -> dict[str, Any]:
    """Metadata of a key that takes one of ``choices``."""
    return {"key": ("choice", {"choices": choices}, help)}


def flag(*, help: str = "") -> dict[str, Any]:
    """Metadata of a true/false key."""
    return {"key": ("boolean", {}, help)}


def _declared(cls: type) -> list[tuple[dataclasses.Field[Any], str, dict[str, Any], str]]:
    out = []
    for f in dataclasses.fields(cls):
        decl = f.metadata.get("key")
        if decl is not None:
            kind, opts, help_ = decl
            out.append((f, kind, opts, help_))
    return out


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return _MISSING


def _decl(cls: type, name: str) -> tuple[dataclasses.Field[Any], str, dict[str, Any], str]:
    for f, kind, opts, help_ in _declared(cls):
        if f.name == name:
            return f, kind, opts, help_
    raise KeyError(f"{cls.__name__}.{name} is not declared")


_FIELD = object()  # read_field's default: the field's own


def read_field(
    sec: Section, cls: type, name: str, *, key: str | None = None, default: Any = _FIELD
) -> Any:
    """The declared field ``name`` of ``cls`` read from ``sec`` (as key ``key``, default the
    field's name), with the field's default, or ``default`` if given (``REQUIRED``: none)."""
    f, kind, opts, _help = _decl(cls, name)
    d = _default(f) if default is _FIELD else default
    k = key or name
    if kind == "number":
        return sec.number(k, d, **opts)
    if kind == "choice":
        return sec.choice(k, tuple(opts["choices"]), d)
    return sec.boolean(k, d)


def number_schema(opts: dict[str, Any]) -> dict[str, Any]:
    """JSON Schema of a number key read with ``Section.number(**opts)`` (``default`` in
    ``opts`` too, for a registry's parameters)."""
    t: dict[str, Any] = {"type": "integer" if opts.get("integer") else "number"}
    lo, hi = opts.get("lo"), opts.get("hi")
    # number() refuses anything beyond 1e12 whatever the key's own range
    if lo is None:
        t["minimum"] = -1e12
    else:
        t["exclusiveMinimum" if opts.get("lo_open") else "minimum"] = lo
    t["maximum"] = 1e12 if hi is None else min(hi, 1e12)
    if "default" in opts:
        t["default"] = opts["default"]
    return t


def field_schema(cls: type, name: str, *, default: Any = _FIELD) -> dict[str, Any]:
    """JSON Schema of the declared field ``name`` of ``cls`` (its default, or ``default``)."""
    f, kind, opts, help_ = _decl(cls, name)
    d = _default(f) if default is _FIELD else default
    if kind == "number":
        t = number_schema(opts)
        if opts.get("allow_none"):
            t = {"anyOf": [t, {"type": "null"}]}
    elif kind == "choice":
        t = {"enum": list(opts["choices"])}
    else:
        t = {"anyOf": [{"type": "boolean"}, {"enum": [0, 1]}]}
    if help_:
        t["description"] = help_
    if d is not _MISSING:
        t["default"] = d
    return t


def read_spec(sec: Section, cls: type, *, done: bool = True) -> Any:
    """An instance of the declared dataclass ``cls`` from ``sec`` (then ``sec.done()``)."""
    values = {f.name: read_field(sec, cls, f.name) for f, *_ in _declared(cls)}
    if done:
        sec.done()
    return cls(**values)


def spec_schema(cls: type) -> dict[str, Any]:
    """JSON Schema of the declared dataclass ``cls`` (one object, no other keys)."""
    props = {f.name: field_schema(cls, f.name) for f, *_ in _declared(cls)}
    required = [f.name for f, *_ in _declared(cls) if _default(f) is _MISSING]
    out: dict[str, Any] = {"type": "object", "properties": props, "additionalProperties": False}
    if required:
        out["required"] = required
    return out
