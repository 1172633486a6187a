"""A dependency-free progress bar with frames/s, drawn only on a terminal."""

from __future__ import annotations

import sys
import time


class Progress:
    """Progress over ``total`` items (``None`` if unknown) written to stderr.

    Example:
        >>> with Progress(3, "detect", enabled=False) as bar:
        ...     for _ in range(3):
        ...         bar.update()
        >>> bar.count
        3
    """

    def __init__(self, total: int | None, desc: str, unit: str = "frames",
                 enabled: bool | None = None, stream=None):
        self.total, self.desc, self.unit = total, desc, unit
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.count = 0
        self.start = time.perf_counter()
        self._last_draw = 0.0
        self._drawn = 0  # length of the bar line on the terminal, 0 if none

    @property
    def rate(self) -> float:
        elapsed = time.perf_counter() - self.start
        return self.count / elapsed if elapsed > 0 else 0.0

    def update(self, n: int = 1) -> None:
        self.count += n
        now = time.perf_counter()
        if self.enabled and (now - self._last_draw > 0.1 or self.count == self.total):
            self._last_draw = now
            self._draw()

    def _draw(self) -> None:
        if self.total:
            frac = min(self.count / self.total, 1.0)
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            text = f"\r{self.desc} [{bar}] {self.count}/{self.total} {self.rate:.1f} {self.unit}/s"
        else:
            text = f"\r{self.desc} {self.count} {self.unit} {self.rate:.1f} {self.unit}/s"
        self.stream.write(text)
        self.stream.flush()
        self._drawn = len(text) - 1

    def write(self, line: str) -> None:
        """Print ``line`` on a line of its own (to the bar's stream): the bar is cleared
        first and drawn again below it, so messages never run into the bar.

        Example:
            >>> import io
            >>> out = io.StringIO()
            >>> with Progress(2, "detect", enabled=False, stream=out) as bar:
            ...     bar.write("frame 0 had no lanes")
            >>> print(out.getvalue(), end="")
            frame 0 had no lanes
        """
        if self.enabled and self._drawn:
            self.stream.write("\r" + " " * self._drawn + "\r")
        self.stream.write(line + "\n")
        if self.enabled and self._drawn:
            self._draw()
        else:
            self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self._draw()
            self.stream.write("\n")
            self.stream.flush()
