"""A one-line text progress bar for the commands (the library only calls back)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """``bar(stage, done, total)`` redraws ``stage [#####-----] done/total  12.3 s``.

    On a terminal the line is redrawn in place; otherwise (a log, a pipe) a line is written
    per stage at its end, so logs stay short.
    """

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.t0 = time.monotonic()
        self._stage: str | None = None
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, stage: str, done: int, total: int) -> None:
        if stage != self._stage:
            self._stage = stage
        fill = int(self.width * done / total) if total else self.width
        line = (
            f"{stage:<32} [{'#' * fill}{'-' * (self.width - fill)}] {done}/{total}"
            f"  {time.monotonic() - self.t0:6.1f} s"
        )
        if self._tty:
            self.stream.write("\r" + line + ("\n" if done >= total else ""))
            self.stream.flush()
        elif done >= total:
            self.stream.write(line + "\n")
            self.stream.flush()
