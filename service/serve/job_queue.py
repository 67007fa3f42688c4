"""The bounded work queue both interfaces submit detections to: a fixed number of worker
threads and a fixed number of waiting places; when all are taken a request is refused at once
(busy) rather than piling up, and one that waited past its deadline is not started."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

from service.core.errors import BusyError, DeadlineExceededError

T = TypeVar("T")


class JobQueue:
    """`workers` detections run at once, `capacity` more wait."""

    def __init__(self, workers: int, capacity: int) -> None:
        self.workers, self.capacity = workers, capacity
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="detect")
        self._places = threading.BoundedSemaphore(workers + capacity)
        self._lock = threading.Lock()
        self.in_flight = 0

    def submit(self, fn: Callable[..., T], *args, deadline: float | None = None) -> Future:
        """Run fn(*args, deadline=deadline) on a worker; BusyError when no place is free."""
        if not self._places.acquire(blocking=False):
            raise BusyError(
                f"all {self.workers} workers are busy and {self.capacity} requests are "
                "waiting; retry shortly"
            )
        with self._lock:
            self.in_flight += 1

        def run() -> T:
            if deadline is not None and time.monotonic() > deadline:
                raise DeadlineExceededError("the request's deadline passed while it was queued")
            return fn(*args, deadline=deadline)

        try:
            future = self._executor.submit(run)
        except RuntimeError:
            self._release(None)
            raise BusyError("the server is shutting down") from None
        future.add_done_callback(self._release)
        return future

    def _release(self, _future: Future | None) -> None:
        with self._lock:
            self.in_flight -= 1
        self._places.release()

    def shutdown(self) -> None:
        """Finish what was submitted, accept nothing more."""
        self._executor.shutdown(wait=True)
