"""A progress bar on standard error, drawn only when standard error is a terminal."""

from __future__ import annotations

import sys
from typing import TextIO


class ProgressBar:
    """Callable as ``progress(done, total)``; silent when ``stream`` is not a terminal."""

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30) -> None:
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self.enabled = self.stream.isatty()
        self._drawn = False

    def __call__(self, done: int, total: int, detail: str = "") -> None:
        """Draw ``done`` of ``total``, followed by ``detail`` (e.g. failures and an ETA)."""
        if not self.enabled or total <= 0:
            return
        filled = round(self.width * done / total)
        bar = "#" * filled + "-" * (self.width - filled)
        tail = f" {detail}" if detail else ""
        self.stream.write(f"\r{self.label} [{bar}] {done}/{total}{tail}\x1b[K")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """End the bar's line, if one was drawn."""
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False
