"""Progress on stderr for long runs: on only when stderr is a terminal and not --quiet."""
from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress", "NullProgress"]


class NullProgress:
    def stage(self, name: str, total: int) -> "NullProgress":
        return self

    def update(self, done: int) -> None:
        pass

    def done(self) -> None:
        pass

    def __call__(self, done: int) -> None:
        pass


class Progress(NullProgress):
    """``p = Progress(); s = p.stage("kinematics", n); s(i); s.done()``; at most ~10 redraws/s."""

    def __init__(self, stream: TextIO | None = None, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.name = ""
        self.total = 0
        self._last = 0.0
        self._start = 0.0

    def stage(self, name: str, total: int) -> "Progress":
        self.name, self.total = name, max(int(total), 1)
        self._start = time.monotonic()
        self._last = 0.0
        return self

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.1 and done < self.total:
            return
        self._last = now
        pct = 100.0 * min(done, self.total) / self.total
        self.stream.write(f"\r{self.name:<12} {pct:5.1f}%  {done}/{self.total}  {now - self._start:6.1f}s")
        self.stream.flush()

    __call__ = update

    def done(self) -> None:
        if self.enabled:
            self.update(self.total)
            self.stream.write("\n")
            self.stream.flush()
