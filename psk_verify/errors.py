"""Error types.

``InputError`` is the only exception a user should ever see: bad input (a case
file, a CL file, a mesh). The CLI prints ``str(err)`` as one line on stderr and
exits with status 2. Everything else is a bug and keeps its traceback.
"""
from __future__ import annotations

__all__ = ["InputError", "OutputError", "PskError"]


class PskError(Exception):
    """Base class of every psk_verify exception."""


class InputError(PskError):
    """Bad input: names the file, the key (or 1-based line) and what was expected.

    >>> str(InputError("case.toml", "machine.hexapod.stroke", "expected [min, max] with min < max, got [950, 250]"))
    'case.toml: machine.hexapod.stroke: expected [min, max] with min < max, got [950, 250]'
    """

    def __init__(self, file: str, where: str | None, message: str):
        self.file = str(file)
        self.where = where
        self.message = message
        parts = [self.file]
        if where:
            parts.append(str(where))
        parts.append(message)
        super().__init__(": ".join(parts))

    def __str__(self) -> str:  # one line, always
        return " ".join(super().__str__().split())


class OutputError(InputError):
    """The outputs cannot be written where ``--out`` points (a full or read-only file
    system, no permission, a name too long, a file in the way). SPEC 8 has one status
    for "the run could not be done as asked", so the CLI treats it like bad input:
    one line naming the folder and the operating system's reason, exit 2, and the
    output folder as it was."""
