"""Typed, validated reading of TOML tables, with errors that name file and key.

Every case key is read through a :class:`Section`; each read records the key, so
that after parsing :meth:`CaseDocument.unused_keys` lists the keys nobody read
(they are warned about, never silently ignored). Values are checked for type,
finiteness, shape and range; a violation raises :class:`InputError` naming the
file and the dotted key.

TOML is parsed with :mod:`tomllib` only (no eval, no pickle, no YAML).
"""
from __future__ import annotations

import math
import os
import stat
import tomllib
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ..errors import InputError
from ..tolerances import DEFAULT_TOLERANCES

__all__ = ["CaseDocument", "Section", "REQUIRED"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


MAX_CASE_BYTES = 1 << 20
"""A case file larger than this (1 MiB) is refused: cases are short text; meshes and
CL files are separate files."""
MAX_KEY_DEPTH = 64
"""Dotted keys deeper than this are refused before parsing: tomllib takes time and
memory quadratic in the depth, so a short file of deep keys could exhaust both
(measured: docs/decisions.md)."""


def _check_key_depth(file: str, text: str) -> None:
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.lstrip()
        key = s if s.startswith("[") else s.split("=", 1)[0]
        if key.count(".") > MAX_KEY_DEPTH:
            raise InputError(file, f"line {lineno}", f"a key nested more than {MAX_KEY_DEPTH} levels deep")


class CaseDocument:
    """A parsed TOML file and the set of keys read from it."""

    def __init__(self, path: str | Path, data: dict | None = None):
        self.path = Path(path)
        self.file = str(path)
        if data is None:
            if "\x00" in self.file:
                raise InputError(self.file.encode("unicode_escape").decode("ascii"), None, "a file name cannot contain a NUL byte")
            try:
                if not stat.S_ISREG(os.stat(self.path).st_mode):  # a FIFO or device would block or never end
                    raise InputError(self.file, None, "not a regular file")
                with open(self.path, "rb") as fh:
                    raw = fh.read(MAX_CASE_BYTES + 1)
            except OSError as exc:
                raise InputError(self.file, None, f"cannot read file ({exc.strerror or exc})") from None
            if len(raw) > MAX_CASE_BYTES:
                raise InputError(self.file, None, f"a case file is small text; this one is over {MAX_CASE_BYTES} bytes")
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise InputError(self.file, None, "not UTF-8 text") from None
            _check_key_depth(self.file, text)
            try:
                data = tomllib.loads(text)
            except tomllib.TOMLDecodeError as exc:
                raise InputError(self.file, None, f"invalid TOML ({exc})") from None
            except RecursionError:
                raise InputError(self.file, None, "invalid TOML (arrays or tables nested too deeply)") from None
            except ValueError as exc:  # e.g. an integer of more than 4300 digits
                raise InputError(self.file, None, f"invalid TOML ({exc})") from None
        self.data = data
        self.used: set[str] = set()

    def root(self) -> "Section":
        return Section(self, self.data, "")

    def section(self, dotted: str) -> "Section":
        sec = self.root()
        for part in dotted.split("."):
            sec = sec.table(part)
        return sec

    def unused_keys(self) -> list[str]:
        out: list[str] = []

        def walk(d: dict, prefix: str) -> None:
            for k, v in d.items():
                key = f"{prefix}{k}"
                if isinstance(v, dict):
                    if key not in self.used and not any(u.startswith(key + ".") for u in self.used):
                        out.append(key)
                    else:
                        walk(v, key + ".")
                elif key not in self.used:
                    out.append(key)

        walk(self.data, "")
        return sorted(out)


class Section:
    """One TOML table; ``prefix`` is its dotted path (``machine.hexapod``)."""

    def __init__(self, doc: CaseDocument, data: dict, prefix: str):
        self.doc = doc
        self.data = data
        self.prefix = prefix

    # -- helpers -------------------------------------------------------------
    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str | None, message: str) -> InputError:
        return InputError(self.doc.file, self.key(name) if name else (self.prefix or None), message)

    def has(self, name: str) -> bool:
        return name in self.data

    def _get(self, name: str, default: Any) -> Any:
        if name not in self.data:
            if default is REQUIRED:
                raise self.error(name, "missing required key")
            return default
        self.doc.used.add(self.key(name))
        return self.data[name]

    def mark_used(self, name: str) -> None:
        self.doc.used.add(self.key(name))

    # -- typed getters -------------------------------------------------------
    def table(self, name: str, *, required: bool = False) -> "Section":
        if name not in self.data:
            if required:
                raise self.error(name, "missing required table")
            return Section(self.doc, {}, self.key(name))
        value = self.data[name]
        if not isinstance(value, dict):
            raise self.error(name, f"expected a table, got {_describe(value)}")
        self.doc.used.add(self.key(name))
        return Section(self.doc, value, self.key(name))

    def number(
        self,
        name: str,
        default: Any = REQUIRED,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
        nonnegative: bool = False,
        unit: str = "",
    ) -> float | None:
        value = self._get(name, default)
        if value is None or value is default and not isinstance(default, (int, float)):
            return value
        return self._check_number(name, value, minimum, maximum, positive, nonnegative, unit)

    def _check_number(self, name, value, minimum, maximum, positive, nonnegative, unit, index: str = "") -> float:
        what = f"a number{f' ({unit})' if unit else ''}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f"expected {what}{index}, got {_describe(value)}")
        try:
            x = float(value)
        except OverflowError:  # a TOML integer beyond the float range
            x = math.inf
        if not math.isfinite(x):
            raise self.error(name, f"expected a finite number{index}, got {_describe(value)}")
        tol = DEFAULT_TOLERANCES
        if unit == "mm" and not abs(x) <= tol.max_abs_mm:
            raise self.error(name, f"expected a length within +-{tol.max_abs_mm:g} mm{index}, got {_describe(value)}")
        if unit == "deg" and not abs(x) <= tol.max_abs_deg:
            raise self.error(name, f"expected an angle within +-{tol.max_abs_deg:g} deg{index}, got {_describe(value)}")
        # a size (positive or >= 0) is 0 or at least the smallest one the checks can square and
        # divide by without underflow (1e-300 mm gave ZeroDivisionError, issue 18)
        smallest = tol.min_length_mm if unit == "mm" else tol.min_angle_deg if unit == "deg" else None
        if smallest is not None and (positive or nonnegative) and 0 < abs(x) < smallest:
            raise self.error(name, f"expected {'a positive number' if positive else 'a number >= 0'} of at least {smallest:g} {unit}"
                                   f"{' (or 0)' if nonnegative and not positive else ''}{index}, got {_describe(value)}")
        if positive and not x > 0:
            raise self.error(name, f"expected a positive number{index}, got {value}")
        if nonnegative and not x >= 0:
            raise self.error(name, f"expected a number >= 0{index}, got {value}")
        if minimum is not None and x < minimum:
            raise self.error(name, f"expected a number >= {minimum}{index}, got {value}")
        if maximum is not None and x > maximum:
            raise self.error(name, f"expected a number <= {maximum}{index}, got {value}")
        return x

    def integer(self, name: str, default: Any = REQUIRED, *, minimum: int | None = None) -> int:
        value = self._get(name, default)
        if value is default and default is not REQUIRED:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"expected an integer, got {_describe(value)}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"expected an integer >= {minimum}, got {value}")
        return int(value)

    def boolean(self, name: str, default: Any = REQUIRED) -> bool:
        value = self._get(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"expected true or false, got {_describe(value)}")
        return value

    def string(self, name: str, default: Any = REQUIRED, *, choices: Sequence[str] | None = None) -> str:
        value = self._get(name, default)
        if value is default and default is not REQUIRED:
            return value
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {_describe(value)}")
        if choices is not None and value not in choices:
            raise self.error(name, f"expected one of {', '.join(repr(c) for c in choices)}, got {value!r}")
        return value

    def array(
        self,
        name: str,
        shape: tuple[int | None, ...],
        default: Any = REQUIRED,
        *,
        unit: str = "",
        positive: bool = False,
        nonnegative: bool = False,
    ) -> np.ndarray | None:
        """A numeric array of the given shape (``None`` in a shape = any length >= 1)."""
        value = self._get(name, default)
        if value is None or (value is default and default is not REQUIRED):
            return None if value is None else np.array(value, dtype=float)
        want = "x".join("N" if s is None else str(s) for s in shape)
        what = f"a {want} array of numbers{f' ({unit})' if unit else ''}"

        def check(v: Any, dims: tuple[int | None, ...], idx: tuple[int, ...]) -> Any:
            if not dims:
                where = "" if not idx else " at [" + "][".join(str(i) for i in idx) + "]"
                return self._check_number(name, v, None, None, positive, nonnegative, unit, where)
            if not isinstance(v, list):
                raise self.error(name, f"expected {what}, got {_describe(value)}")
            n = dims[0]
            if (n is not None and len(v) != n) or (n is None and len(v) == 0):
                raise self.error(name, f"expected {what}, got {len(v)} entries{'' if not idx else ' in row ' + str(idx[0])}")
            return [check(x, dims[1:], idx + (i,)) for i, x in enumerate(v)]

        return np.array(check(value, shape, ()), dtype=float)

    def keys(self) -> Iterable[str]:
        return self.data.keys()
