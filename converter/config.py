"""Reading the user's TOML files (scenarios, subject descriptions); their schemas: :mod:`converter.schema`."""

from __future__ import annotations

import tomllib
from pathlib import Path

from converter.errors import InputError
from converter.schema import Table, validate


def read_toml(path: str | Path, what: str) -> dict:
    """The tables of the TOML file ``path``; :class:`InputError` naming the file if it is missing
    (``"<path>: <what> file not found"``) or not valid UTF-8 TOML."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {what} file not found")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None


def read_checked(path: str | Path, what: str, schema: Table) -> dict:
    """The TOML file ``path`` checked against ``schema`` (:func:`converter.schema.validate`):
    unknown tables and keys, wrong types, out-of-range values and paths leaving the file's folder
    are one-line :class:`InputError`s naming the file and the key."""
    return validate(read_toml(path, what), schema, path)
