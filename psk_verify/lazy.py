"""Lazy re-exports for the subpackages (PEP 562).

A subpackage names its public objects and the module each lives in; that module is
imported on first use, so importing a subpackage loads nothing else and start-up
pays only for what a command uses. One helper, so the six subpackages share one
definition of how a name is found, cached and listed.
"""
from __future__ import annotations

import sys
from importlib import import_module
from typing import Callable

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: dict[str, str]) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package``, whose public ``name`` lives in
    its submodule ``exports[name]``. A name found once is stored in the package, so the
    next lookup is a plain attribute."""

    def __getattr__(name: str) -> object:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(f".{module}", package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__
