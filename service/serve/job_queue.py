"""The bounded work queue both interfaces submit detections to: a fixed number of worker
threads and waiting places, and a budget of image pixels admitted at once. A place is taken
before a request's body is read, so a full server refuses a request unread (after waiting a
moment for a place, so that clients retrying at once do not storm it); a request that would
overrun the pixel budget is refused; one that waited past its deadline is not started."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

from service.core.errors import BusyError, DeadlineExceededError

T = TypeVar("T")

WAIT_POLL_S = 0.02
"""How often a request waiting on an event loop for a place looks for one: a small share of
one detection."""


class JobQueue:
    """`workers` detections run at once, `capacity` more wait, and the requests admitted
    (running or waiting) carry at most `max_pixels` image pixels together."""

    def __init__(self, workers: int, capacity: int, max_pixels: int) -> None:
        self.workers, self.capacity, self.max_pixels = workers, capacity, max_pixels
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="detect")
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)  # notified when a place is given back
        self._free = workers + capacity
        self._waiting = 0
        self.in_flight = 0
        self.pixels = 0

    @property
    def waiting(self) -> int:
        """Requests waiting for a place now (reserve with wait_s)."""
        return self._waiting

    @property
    def _waiters_full(self) -> bool:
        """As many wait for a place as the queue has places (held under the lock)."""
        return self._waiting >= self.workers + self.capacity

    def busy_message(self) -> str:
        return (
            f"all {self.workers} workers are busy and {self.capacity} requests are waiting; "
            "retry shortly"
        )

    def reserve(self, wait_s: float = 0.0) -> Place:
        """A place in the queue. When none is free, wait up to `wait_s` for one (at most as many
        wait as the queue has places; more are refused at once), then BusyError."""
        give_up = time.monotonic() + wait_s
        with self._changed:
            while self._free == 0:
                left = give_up - time.monotonic()
                if left <= 0 or self._waiters_full:
                    raise BusyError(self.busy_message())
                self._waiting += 1
                try:
                    self._changed.wait(left)
                finally:
                    self._waiting -= 1
            self._free -= 1
        return Place(self)

    async def reserve_async(self, wait_s: float = 0.0) -> Place:
        """reserve() for an event loop: it looks for a place every WAIT_POLL_S instead of
        blocking its thread."""
        give_up = time.monotonic() + wait_s
        while True:
            with self._lock:
                if self._free:
                    self._free -= 1
                    return Place(self)
                if time.monotonic() + WAIT_POLL_S > give_up or self._waiters_full:
                    raise BusyError(self.busy_message())
                self._waiting += 1
            try:
                await asyncio.sleep(WAIT_POLL_S)
            finally:
                with self._lock:
                    self._waiting -= 1

    def _give_back(self) -> None:
        with self._changed:
            self._free += 1
            self._changed.notify()

    def _admit(self, pixels: int) -> None:
        with self._lock:
            if self.pixels and self.pixels + pixels > self.max_pixels:
                raise BusyError(
                    f"{self.pixels / 1e6:.1f} megapixels are being processed or waiting and "
                    f"this request brings {pixels / 1e6:.1f}, over the server's "
                    f"{self.max_pixels / 1e6:.1f} (--megapixels-in-flight); retry shortly"
                )
            self.pixels += pixels
            self.in_flight += 1

    def _run(self, fn: Callable[..., T], args, deadline: float | None) -> T:
        if deadline is not None and time.monotonic() > deadline:
            raise DeadlineExceededError("the request's deadline passed while it was queued")
        return fn(*args, deadline=deadline)

    def _finish(self, pixels: int) -> None:
        with self._lock:
            self.in_flight -= 1
            self.pixels -= pixels

    def shutdown(self) -> None:
        """Finish what was submitted, accept nothing more."""
        self._executor.shutdown(wait=True)


class Place:
    """A reserved place in a JobQueue: submit one job with it, or release it."""

    def __init__(self, queue: JobQueue) -> None:
        self.queue, self._held = queue, True

    def submit(
        self, fn: Callable[..., T], *args, deadline: float | None = None, pixels: int = 0
    ) -> Future:
        """Run fn(*args, deadline=deadline) on a worker; BusyError (and the place released) when
        the request's `pixels` would overrun the budget."""
        queue = self.queue
        try:
            queue._admit(pixels)
        except BusyError:
            self.release()
            raise
        try:
            future = queue._executor.submit(queue._run, fn, args, deadline)
        except RuntimeError:
            queue._finish(pixels)
            self.release()
            raise BusyError("the server is shutting down") from None
        self._held = False

        def done(_future: Future) -> None:
            queue._finish(pixels)
            queue._give_back()

        future.add_done_callback(done)
        return future

    def release(self) -> None:
        """Give the place back (the request was refused before it was submitted)."""
        if self._held:
            self._held = False
            self.queue._give_back()

    def __enter__(self) -> Place:
        return self

    def __exit__(self, *exc) -> None:
        self.release()
