"""The suite's one progress line on stderr, with an ETA: bench cells (done, running, left) or train steps.

On a terminal the line is redrawn in place; otherwise (CI logs, pipes) a line
is printed whenever the done count changes and at least once a minute, so logs
stay short but a long lockstep group still shows its ETA.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _fmt_s(seconds: float) -> str:
    seconds = int(round(max(0.0, seconds)))  # round: float noise must not turn 50 s into 0m49s
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s"


class ProgressBar:
    """Cells done / running / left for one bench run, or ``unit`` counted for one train run.

    The ETA extrapolates the rate at which cells finished *in this run* (cells
    already done when it started are excluded, so a resume does not look
    instant), spread over the ``running`` cells that finish in parallel.
    """

    def __init__(
        self,
        total: int,
        done: int = 0,
        *,
        stream: TextIO | None = None,
        enabled: bool = True,
        width: int = 24,
        log_every: float = 60.0,
        unit: str = "cells",
    ) -> None:
        self.total, self.width, self.log_every, self.unit = total, width, log_every, unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self._start = time.monotonic()
        self._done0 = done
        self._last: tuple[int, int] | None = None
        self._printed = self._start
        self._drawn = float("-inf")
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    @property
    def done_before(self) -> int:
        """Cells already done when the bar started (counted in every line's done)."""
        return self._done0

    def line(self, done: int, running: int, partial: float = 0.0, now: float | None = None) -> str:
        """The text of the progress line (also used by tests).

        ``partial`` is the summed progress (0..1 each) of the running cells:
        a long lockstep group moves the ETA before its cells are committed.
        """
        now = time.monotonic() if now is None else now
        left = max(0, self.total - done - running)
        frac = done / self.total if self.total else 1.0
        filled = int(round(frac * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        finished_here = done + partial - self._done0
        elapsed = now - self._start
        if finished_here > 0 and done < self.total:
            eta = f"ETA {_fmt_s(elapsed / finished_here * (self.total - done - partial))}"
        elif done >= self.total:
            eta = f"took {_fmt_s(elapsed)}"
        else:
            eta = "ETA --"
        if self.unit != "cells":
            return f"[{bar}] {done}/{self.total} {self.unit}, {eta}"
        return f"[{bar}] {done}/{self.total} done, {running} running, {left} left, {eta}"

    def update(self, done: int, running: int = 0, partial: float = 0.0) -> None:
        """Show the current counts (no-op when disabled or unchanged).

        On a terminal the line is redrawn at most every 0.1 s; in a log, a cell
        count prints when it changes, a step count once per ``log_every``.
        """
        if not self.enabled:
            return
        key = (done, running)
        now = time.monotonic()
        if self._tty:
            if key != self._last and (now - self._drawn >= 0.1 or done >= self.total):
                self.stream.write("\r" + self.line(done, running, partial) + "\033[K")
                self.stream.flush()
                self._drawn = now
        elif (
            self._last is None
            or now - self._printed >= self.log_every
            or (self.unit == "cells" and done != self._last[0])
        ):
            self.stream.write(self.line(done, running, partial) + "\n")
            self.stream.flush()
            self._printed = now
        self._last = key

    def close(self) -> None:
        if self.enabled and self._tty:
            self.stream.write("\n")
            self.stream.flush()
