"""The render progress bar both backends draw."""
from __future__ import annotations

import sys
from typing import Any


class Progress:
    """A render's progress bar (tqdm) on stderr, ``with Progress(total, enabled) as bar:
    ... bar.update(done)``: drawn only on a terminal (never into a log or a pipe) and
    only once the render has run for ``delay`` seconds; nothing at all unless enabled."""

    def __init__(self, total: int, enabled: bool, unit: str = "tile", delay: float = 1.0,
                 file: Any = None) -> None:
        self._bar: Any = None
        if enabled and total > 0:
            from tqdm import tqdm
            self._bar = tqdm(total=total, desc="rendering", unit=unit, delay=delay,
                             disable=None, file=file if file is not None else sys.stderr,
                             dynamic_ncols=True)

    def update(self, done: int) -> None:
        """``done`` of the total steps are finished."""
        if self._bar is not None and done > self._bar.n:
            self._bar.update(done - self._bar.n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
