"""A plain progress bar on stderr for long jobs: count, rate and time left."""

from __future__ import annotations

import sys
import time


class Progress:
    """`step()` after each finished item; redraws at most every half second.

    `budget_s`: a time budget that may end the job before its `total` (a training run's
    --budget-minutes), of which `spent_s` went in earlier sittings; the bar and the time left
    then follow whichever comes first, the count or the budget."""

    def __init__(
        self,
        total: int,
        what: str,
        done: int = 0,
        stream=None,
        budget_s: float | None = None,
        spent_s: float = 0.0,
    ) -> None:
        self.total, self.what, self.done = total, what, done
        self.budget_s, self.spent_s = budget_s, spent_s
        self.stream = stream or sys.stderr
        self.start, self.start_done, self.last = time.perf_counter(), done, 0.0
        self._draw(force=True)

    def step(self, n: int = 1) -> None:
        self.done += n
        self._draw(force=self.done >= self.total)

    def close(self) -> None:
        self._draw(force=True)
        self.stream.write("\n")
        self.stream.flush()

    def _draw(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self.last < 0.5:
            return
        self.last = now
        fraction = self.done / self.total if self.total else 1.0
        elapsed = now - self.start
        made = self.done - self.start_done
        rate = f"{elapsed / made:5.2f} s each" if made else "   -- s each"
        left = (self.total - self.done) * elapsed / made if made else 0.0
        eta = f"{_clock(left)} left" if made else ""
        if self.budget_s is not None:
            budget_left = max(self.budget_s - self.spent_s - elapsed, 0.0)
            if not made or budget_left < left:
                fraction = min((self.spent_s + elapsed) / self.budget_s, 1.0)
                eta = f"{_clock(budget_left)} of the budget left"
        bar = "#" * int(30 * fraction) + "-" * (30 - int(30 * fraction))
        line = f"\r[{bar}] {self.done}/{self.total} {self.what}  {rate}  {eta}"
        self.stream.write(line.ljust(80))
        self.stream.flush()


def _clock(seconds: float) -> str:
    """Seconds as minutes:seconds."""
    return f"{int(seconds // 60):d}:{int(seconds % 60):02d}"
