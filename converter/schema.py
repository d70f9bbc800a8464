"""Declarative schemas of the TOML files users write (scenarios, subject descriptions, ...).

A reader declares what its file may hold and :func:`validate` (or
:func:`converter.config.read_checked`) checks a parsed file against it; a new file kind (a
motion.toml, a cohort.toml) declares its own ``Table`` the same way::

    PROTOCOL = Table({"settle": Number(0.0, 600.0, default=0.1), ...})
    SCHEMA = Table({"scenario": Table({...}), "protocol": PROTOCOL, ...})
    data = validate(read_toml(path, "scenario"), SCHEMA, path)

The rules, the same for every file:

* Unknown tables and keys are errors, with a "did you mean" suggestion (``difflib``):
  ``scenario.toml: unknown table [protocl] (did you mean [protocol]?)``.
* Every value is type- and range-checked; the message shows the key path and the value
  (``scenario.toml: [protocol] end = -1: out of range (0, 600] (s)``). NaN and infinity are refused.
* File paths (:class:`FilePath`) are resolved, symlinks included, relative to the file's folder and
  must stay inside it unless the file sets ``allow_outside = true`` at its top (a root key declared
  by ``Table(..., outside_key="allow_outside")``).
* The result is a plain ``dict``: the keys present, plus every declared ``default``; paths are
  :class:`pathlib.Path` (resolved).

Every error is one line, an :class:`~converter.errors.InputError` naming the file.
"""

from __future__ import annotations

import copy
import difflib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from converter.errors import InputError

MISSING = object()
"""Default of a key that stays absent from the result when the file omits it."""


@dataclass(frozen=True)
class Context:
    """Where a value sits: the ``file`` (as named to the user), its folder ``base`` (resolved),
    whether paths may leave that folder, and the key path inside the file."""

    file: str
    base: Path
    allow_outside: bool = False
    keys: tuple[str, ...] = ()

    def at(self, key: str) -> Context:
        return Context(self.file, self.base, self.allow_outside, (*self.keys, key))

    def location(self) -> str:
        """``[table.sub] key``, or the bare key at the top of the file."""
        names = [_bare(k) for k in self.keys]
        if len(names) <= 1:
            return "".join(names)
        return f"[{'.'.join(names[:-1])}] {names[-1]}"

    def table_name(self) -> str:
        return "[" + ".".join(_bare(k) for k in self.keys) + "]" if self.keys else "the top level"

    def error(self, message: str) -> InputError:
        return InputError(one_line(f"{self.file}: {message}"))

    def bad(self, value: object, problem: str) -> InputError:
        return self.error(f"{self.location()} = {show(value)}: {problem}")


def one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


def _bare(key: str) -> str:
    ok = key and all(c.isalnum() or c in "-_" for c in key) and key.isascii()
    return key if ok else json.dumps(key)


def show(value: object, limit: int = 200) -> str:
    """A value as the user wrote it (TOML-like), shortened."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, (str, int, float)):
        text = json.dumps(value) if not isinstance(value, float) or math.isfinite(value) else repr(value)
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{_bare(str(k))} = {show(v, limit)}" for k, v in value.items()) + "}"
    elif isinstance(value, list):
        text = "[" + ", ".join(show(v, limit) for v in value) + "]"
    else:
        text = str(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def suggest(word: str, choices: Sequence[str], fmt: Callable[[str], str] = lambda s: f"'{s}'") -> str:
    """`` (did you mean 'x'?)`` for the closest choice, else ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f" (did you mean {fmt(close[0])}?)" if close else ""


class Field:
    """One value of a file: :meth:`parse` returns it checked (and converted) or raises."""

    default: object = MISSING
    expected: str = "a value"

    def parse(self, value: object, ctx: Context) -> object:
        raise NotImplementedError


@dataclass(frozen=True)
class Number(Field):
    """A finite number in [lo, hi] (``open_lo``/``open_hi``: strict); ``integer``: whole numbers only."""

    lo: float | None = None
    hi: float | None = None
    default: object = MISSING
    integer: bool = False
    open_lo: bool = False
    open_hi: bool = False
    unit: str = ""

    @property
    def expected(self) -> str:  # type: ignore[override]
        what = "an integer" if self.integer else "a number"
        return f"{what}{f' ({self.unit})' if self.unit else ''} in {self.interval()}"

    def interval(self) -> str:
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{'(' if self.open_lo or self.lo is None else '['}{lo}, {hi}{')' if self.open_hi or self.hi is None else ']'}"

    def parse(self, value: object, ctx: Context) -> object:
        kinds = (int,) if self.integer else (int, float)
        if isinstance(value, bool) or not isinstance(value, kinds):
            raise ctx.bad(value, f"must be {self.expected}")
        if not math.isfinite(value):
            raise ctx.bad(value, "must be finite")
        lo_bad = self.lo is not None and (value <= self.lo if self.open_lo else value < self.lo)
        hi_bad = self.hi is not None and (value >= self.hi if self.open_hi else value > self.hi)
        if lo_bad or hi_bad:
            raise ctx.bad(value, f"out of range {self.interval()}{f' ({self.unit})' if self.unit else ''}")
        return int(value) if self.integer else float(value)


@dataclass(frozen=True)
class Text(Field):
    """A non-empty string, one of ``choices`` when given."""

    choices: tuple[str, ...] | None = None
    default: object = MISSING
    max_length: int = 1000

    @property
    def expected(self) -> str:  # type: ignore[override]
        return "one of " + ", ".join(f'"{c}"' for c in self.choices) if self.choices else "a non-empty string"

    def parse(self, value: object, ctx: Context) -> object:
        if not isinstance(value, str) or not value.strip():
            raise ctx.bad(value, f"must be {self.expected}")
        if len(value) > self.max_length:
            raise ctx.bad(value, f"longer than {self.max_length} characters")
        if self.choices is not None and value not in self.choices:
            raise ctx.bad(value, f"must be {self.expected}{suggest(value, self.choices)}")
        return value


@dataclass(frozen=True)
class Flag(Field):
    """``true`` or ``false``."""

    default: object = MISSING
    expected: str = "true or false"

    def parse(self, value: object, ctx: Context) -> object:
        if not isinstance(value, bool):
            raise ctx.bad(value, "must be true or false")
        return value


@dataclass(frozen=True)
class Names(Field):
    """A list of distinct non-empty strings (from ``choices`` when given); ``min_items`` at least."""

    choices: tuple[str, ...] | None = None
    default: object = MISSING
    min_items: int = 0
    max_items: int = 10000

    @property
    def expected(self) -> str:  # type: ignore[override]
        return "a list of names"

    def parse(self, value: object, ctx: Context) -> object:
        if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
            raise ctx.bad(value, "must be a list of names (strings)")
        if not self.min_items <= len(value) <= self.max_items:
            raise ctx.bad(value, f"needs {self.min_items} to {self.max_items} names")
        for v in value:
            if self.choices is not None and v not in self.choices:
                raise ctx.bad(value, f"unknown name '{v}'{suggest(v, self.choices)} (known: {', '.join(self.choices)})")
        dup = sorted({v for v in value if value.count(v) > 1})
        if dup:
            raise ctx.bad(value, f"lists {', '.join(dup)} twice")
        return list(value)


@dataclass(frozen=True)
class Numbers(Field):
    """A list of finite numbers, each checked by ``item`` (a :class:`Number`: range, integer, unit);
    ``min_items`` to ``max_items`` of them; ``increasing``: strictly increasing; ``distinct``: no repeats."""

    item: Number = Number()
    default: object = MISSING
    min_items: int = 1
    max_items: int = 100000
    increasing: bool = False
    distinct: bool = False

    @property
    def expected(self) -> str:  # type: ignore[override]
        return f"a list of {self.item.expected.removeprefix('a ').removeprefix('an ')}s"

    def parse(self, value: object, ctx: Context) -> object:
        if not isinstance(value, list):
            raise ctx.bad(value, f"must be {self.expected}")
        if not self.min_items <= len(value) <= self.max_items:
            raise ctx.bad(value, f"needs {self.min_items} to {self.max_items} numbers, has {len(value)}")
        out = []
        for i, v in enumerate(value):
            try:
                out.append(self.item.parse(v, ctx))
            except InputError:
                raise ctx.bad(value, f"item {i + 1} ({show(v)}) must be {self.item.expected}") from None
        if self.increasing:
            for i in range(1, len(out)):
                if not out[i] > out[i - 1]:
                    raise ctx.bad(value, f"must be strictly increasing (item {i + 1}, {show(value[i])}, "
                                         f"follows {show(value[i - 1])})")
        if self.distinct:
            dup = sorted({v for v in out if out.count(v) > 1})
            if dup:
                raise ctx.bad(value, f"lists {', '.join(show(v) for v in dup)} twice")
        return out


@dataclass(frozen=True)
class Matrix(Field):
    """A ``rows`` x ``cols`` array of finite numbers (list of lists)."""

    rows: int
    cols: int
    default: object = MISSING

    @property
    def expected(self) -> str:  # type: ignore[override]
        return f"a {self.rows}x{self.cols} array of numbers"

    def parse(self, value: object, ctx: Context) -> object:
        ok = (isinstance(value, list) and len(value) == self.rows
              and all(isinstance(r, list) and len(r) == self.cols for r in value)
              and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for r in value for x in r))
        if not ok:
            raise ctx.bad(value, f"must be {self.expected}")
        return [[float(x) for x in r] for r in value]  # type: ignore[union-attr]


@dataclass(frozen=True)
class FilePath(Field):
    """A file named relative to the TOML file's folder (or absolute): resolved, symlinks included,
    and confined to that folder unless the file allows outside paths. With ``suffixes`` the name
    must end in one of them; ``must_exist``: the file must exist. Returns the resolved Path."""

    suffixes: tuple[str, ...] = ()
    default: object = MISSING
    must_exist: bool = True
    expected: str = "a file path"

    def parse(self, value: object, ctx: Context) -> object:
        if not isinstance(value, str) or not value.strip() or "\0" in value:
            raise ctx.bad(value, "must be a file path (a non-empty string)")
        try:
            resolved = (ctx.base / Path(value).expanduser()).resolve()
        except (OSError, RuntimeError, ValueError) as exc:
            raise ctx.bad(value, f"cannot resolve the path ({exc})") from None
        if not ctx.allow_outside and not resolved.is_relative_to(ctx.base):
            raise ctx.bad(value, f"resolves to {resolved}, outside the file's folder {ctx.base} "
                                 "(put allow_outside = true at the top of the file to allow it)")
        if self.suffixes and not resolved.name.lower().endswith(self.suffixes):
            raise ctx.bad(value, f"must name a {', '.join(self.suffixes)} file")
        if self.must_exist and not resolved.is_file():
            raise ctx.bad(value, f"file {resolved} not found")
        return resolved


@dataclass(frozen=True)
class Either(Field):
    """The first of ``options`` that accepts the value (each tried by its kind: a table value is
    given to the Table options, a string to Text/FilePath, ...)."""

    options: tuple[Field, ...]
    default: object = MISSING

    @property
    def expected(self) -> str:  # type: ignore[override]
        return " or ".join(o.expected for o in self.options)

    def parse(self, value: object, ctx: Context) -> object:
        first: InputError | None = None
        for option in self.options:
            try:
                return option.parse(value, ctx)
            except InputError as exc:
                first = first or exc
                if _fits_kind(option, value):
                    raise  # the value has this option's kind: its own message is the useful one
        raise ctx.bad(value, f"must be {self.expected}") from first


def _fits_kind(option: Field, value: object) -> bool:
    kinds: dict[type, tuple[type, ...]] = {Table: (dict,), Text: (str,), FilePath: (str,), Names: (list,), Numbers: (list,), Matrix: (list,)}
    if isinstance(option, Number):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, kinds.get(type(option), ()))


@dataclass(frozen=True)
class Table(Field):
    """A table with the declared ``keys`` (name -> Field), or with any keys (``values``: the Field
    of every value; ``key_choices``: the names allowed, ``key_noun`` names them in messages,
    ``refused``: names refused with their own message). ``required`` keys must be given;
    ``exclusive``: groups of keys of which exactly one must be given. ``outside_key``: the root
    flag that lets the file's paths leave its folder."""

    keys: Mapping[str, Field] = field(default_factory=dict)
    required: tuple[str, ...] = ()
    values: Field | None = None
    key_choices: tuple[str, ...] | None = None
    key_noun: str = "key"
    refused: Mapping[str, str] = field(default_factory=dict)
    exclusive: tuple[tuple[str, ...], ...] = ()
    default: object = MISSING
    outside_key: str | None = None
    expected: str = "a table"

    def parse(self, value: object, ctx: Context) -> object:
        if not isinstance(value, dict):
            raise ctx.bad(value, f"must be a table{' [' + '.'.join(ctx.keys) + ']' if ctx.keys else ''}")
        specs: dict[str, Field] = {}
        for key, item in value.items():  # the structure first: unknown keys, then missing and exclusive ones
            sub = ctx.at(key)
            if key in self.refused:
                raise ctx.error(f"{sub.table_name() if isinstance(item, dict) else sub.location()}: {self.refused[key]}")
            spec = self.keys.get(key)
            if spec is None and self.values is not None and (self.key_choices is None or key in self.key_choices):
                spec = self.values
            if spec is None:
                raise ctx.error(self._unknown(key, item, ctx))
            specs[key] = spec
        for key in self.required:
            if key not in value:
                raise ctx.error(f"{ctx.table_name()}: missing required key '{key}'")
        for group in self.exclusive:
            given = [k for k in group if k in value]
            if len(given) != 1:
                names = ", ".join(f"'{k}'" for k in group)
                raise ctx.error(f"{ctx.table_name()}: give exactly one of {names} (got {', '.join(given) or 'none'})")
        out = {key: spec.parse(value[key], ctx.at(key)) for key, spec in specs.items()}
        return {**self.defaults(), **out}

    def defaults(self) -> dict[str, object]:
        """The table as an absent one reads: its declared defaults (copies: the caller may change them)."""
        return {k: copy.deepcopy(spec.default) for k, spec in self.keys.items() if spec.default is not MISSING}

    def _unknown(self, key: str, item: object, ctx: Context) -> str:
        choices = list(self.key_choices or ()) + [k for k in self.keys if k not in (self.key_choices or ())]
        tables = [k for k, s in self.keys.items() if isinstance(s, (Table, TableArray))]
        if self.key_noun != "key":
            known = f" (known: {', '.join(choices)})" if choices else ""
            return f"{ctx.table_name()}: unknown {self.key_noun} '{key}'{suggest(key, choices)}{known}"
        if isinstance(item, dict):
            prefix = ".".join(_bare(k) for k in ctx.keys)

            def fmt(s: str) -> str:
                return f"[{prefix + '.' if prefix else ''}{_bare(s)}]"

            return f"unknown table {fmt(key)}{suggest(key, tables or choices, fmt)}"
        where = f" in {ctx.table_name()}" if ctx.keys else " at the top of the file"
        return f"unknown key '{key}'{where}{suggest(key, choices)}"


@dataclass(frozen=True)
class TableArray(Field):
    """An array of tables (``[[name]]``), each checked by ``item``; ``min_items`` at least."""

    item: Table
    min_items: int = 1
    default: object = MISSING
    expected: str = "an array of tables"

    def parse(self, value: object, ctx: Context) -> object:
        if not isinstance(value, list) or len(value) < self.min_items or not all(isinstance(v, dict) for v in value):
            raise ctx.bad(value, f"must be an array of at least {self.min_items} table(s) [[...]]")
        return [self.item.parse(v, ctx.at(str(i))) for i, v in enumerate(value)]


def validate(data: dict, schema: Table, path: str | Path) -> dict:
    """``data`` (a parsed TOML file at ``path``) checked against ``schema``; see the module docstring."""
    path = Path(path)
    base = path.resolve().parent
    allow = False
    if schema.outside_key is not None and schema.outside_key in data:
        allow = bool(Flag().parse(data[schema.outside_key], Context(str(path), base).at(schema.outside_key)))
    return schema.parse(data, Context(str(path), base, allow))  # type: ignore[return-value]
