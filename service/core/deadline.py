"""Checkpoints: a request's deadline, looked at inside the long stages (between the
preprocessing stages, per localization hypothesis, per candidate batch) so that work whose
caller has given up stops there and frees its worker."""

from __future__ import annotations

import time
from collections.abc import Callable

from service.core.errors import DeadlineExceededError

Checkpoint = Callable[[str], None]
"""Called with the stage about to run; raises DeadlineExceededError to stop the work."""


def no_deadline(_stage: str) -> None:
    """The checkpoint of work that may run to the end (offline tools, warm-up)."""


def until(deadline: float | None) -> Checkpoint:
    """The checkpoint of a request due at `deadline` (time.monotonic(); None: never)."""
    if deadline is None:
        return no_deadline

    def check(stage: str) -> None:
        if time.monotonic() > deadline:
            raise DeadlineExceededError(f"the request's deadline passed (stopped before {stage})")

    return check
