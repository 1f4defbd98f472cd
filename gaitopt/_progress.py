"""Progress bar for long stages (tqdm), fed by the solvers' ``progress(done, total)`` callbacks."""

from __future__ import annotations

import sys

__all__ = ["FrameProgress"]


class FrameProgress:
    """A tqdm bar created on the first callback; hidden when disabled or when stderr is not a terminal.

    Parameters
    ----------
    desc : str
        Label of the bar (e.g. ``"IK"``).
    enabled : bool
        False: the callback does nothing (``--quiet``).
    unit : str
        What is counted (default ``"frame"``; ``"iteration"`` for the consistent solve).
    """

    def __init__(self, desc: str, *, enabled: bool = True, unit: str = "frame"):
        self.desc = desc
        self.unit = unit
        # tqdm would hide itself off a terminal anyway; deciding here spares its import (0.1 s)
        stream = sys.stderr
        self.enabled = enabled and stream is not None and hasattr(stream, "isatty") and stream.isatty()
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit=self.unit, leave=False, disable=None)
        self.bar.n = done
        self.bar.refresh()

    def close(self) -> None:
        """Remove the bar (if one was shown)."""
        if self.bar is not None:
            self.bar.close()
