"""Error types.

``InputError`` is the only exception a user should ever see: bad input (a case
file, a CL file, a mesh). The CLI prints ``str(err)`` as one line on stderr and
exits with status 2. Everything else is a bug and keeps its traceback.
"""
from __future__ import annotations

__all__ = ["InputError", "ManifoldError", "OutputError", "PskError", "checked_manifold"]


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


class ManifoldError(PskError):
    """manifold3d could not build a solid psk_verify made (``what``): its ``status()`` was
    not ``NoError``, its constructor refused the mesh, or the mesh was wound inside out.

    Why an error and not the library's behaviour: manifold3d 3.x returns an *empty*
    Manifold with an error status, and an empty piece vanishes from a union without a
    trace (a tube that removes nothing: the cut would report stock left where the tool
    went). These meshes are psk_verify's own (tubes, hulls, worker results, the stock),
    so a refusal is a bug, reported as one line naming what was being built (exit 1).
    Picklable (``args`` are the constructor's), so it crosses from a union worker.

    >>> str(ManifoldError("tube piece 3", "Not manifold"))
    'manifold3d could not build tube piece 3: Not manifold'
    """

    def __init__(self, what: str, status: str):
        super().__init__(what, status)
        self.what = str(what)
        self.status = str(status)

    def __str__(self) -> str:
        return f"manifold3d could not build {self.what}: {self.status}"


def checked_manifold(manifold, what: str):
    """``manifold`` itself when its ``status()`` is ``NoError``, else :class:`ManifoldError`
    naming ``what``. Takes any object with manifold3d's ``status()`` (imports no manifold3d:
    the scene and the cut both use it, and neither may import the other)."""
    status = manifold.status()
    if getattr(status, "name", str(status)) != "NoError":
        raise ManifoldError(what, str(status))
    return manifold
