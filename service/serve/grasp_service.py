"""What the HTTP and gRPC interfaces share: the detector, the cell profiles, the work queue,
metrics, the pick records, the API key, readiness, deadlines and one log line per request."""

from __future__ import annotations

import hmac
import logging
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass

from service.api.schemas import (
    DetectOptions,
    DetectRequest,
    DetectResponse,
    FeedbackRequest,
    FeedbackResponse,
)
from service.core.cell import Cell
from service.core.errors import (
    BIN_FIT_SUSPECT,
    BusyError,
    ErrorKind,
    GraspdError,
    PayloadTooLargeError,
)
from service.grasping.detector import DetectionTrace, Detector, request_pixels
from service.serve.cells import CellRegistry
from service.serve.job_queue import JobQueue, Place
from service.serve.metrics import Metrics
from service.serve.pick_records import Recorder
from service.serve.settings import ServerSettings

ANSWER_MARGIN_S = 0.05
"""The server answers this long before a request's deadline: the time an answer may take to
leave an event loop busy with other requests and reach the caller (a 504 sent at the deadline
itself reached a loaded test client 151 ms late)."""

log = logging.getLogger("graspd.server")

CLIENT_DISCONNECTED = "client_disconnected"
"""Outcome of a request whose client went away before sending all of it: not the server's
fault, and not an error kind (no answer reaches anyone)."""


@dataclass(frozen=True)
class Detection:
    """A finished detection: the answer, what it saw, and the cell it ran in."""

    request: DetectRequest
    response: DetectResponse
    trace: DetectionTrace
    cell: Cell | None


class GraspService:
    """What both interfaces share: the detector, the queue, metrics, the key, readiness."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self.metrics = Metrics()
        self.ready = threading.Event()
        self.detector = Detector(
            settings.models,
            {"suction": settings.suction_scorer, "gripper": settings.gripper_scorer},
            settings.num_points,
            threads=settings.threads,
            device=settings.device,
        )
        self.cells = CellRegistry(settings.cells)
        self.queue = JobQueue(settings.workers, settings.queue, settings.pixels_in_flight)
        self.records = Recorder(settings, self.metrics.record_dropped)

    def authorized(self, key: str | None) -> bool:
        """True when no key is configured or `key` is it."""
        expected = self.settings.api_key
        return expected is None or (
            key is not None and hmac.compare_digest(key.encode(), expected.encode())
        )

    def deadline(self, timeout_s: float | None) -> float:
        """time.monotonic() by which the server answers a request that allows `timeout_s`
        (None: the default): ANSWER_MARGIN_S before the caller stops waiting."""
        limit = self.settings.request_timeout_s
        allowed = limit if timeout_s is None else min(timeout_s, limit)
        return time.monotonic() + max(allowed - ANSWER_MARGIN_S, 0.0)

    def reserve(self, deadline: float) -> Place:
        """A place in the queue, taken before the request's body is read: waited for up to
        --busy-wait-s (within the deadline) when every place is taken; BusyError when none
        came, or at once while the server is starting or stopping."""
        return self.queue.reserve(self._wait_s(deadline))

    async def reserve_async(self, deadline: float) -> Place:
        """reserve() without blocking the event loop."""
        return await self.queue.reserve_async(self._wait_s(deadline))

    def _wait_s(self, deadline: float) -> float:
        if not self.ready.is_set():
            raise BusyError("the server is starting or stopping; retry shortly")
        return max(min(self.settings.busy_wait_s, deadline - time.monotonic()), 0.0)

    def submit(self, place: Place, request: DetectRequest, deadline: float) -> Future:
        """Queue a detection in its reserved place. Refused at once: UnknownCellError for a
        cell it has no profile for, SceneError for a scene it cannot read,
        PayloadTooLargeError when its views have more pixels than a request may, BusyError
        when they would overrun the server's pixel budget."""
        cell = self.cells.get(request.cell) if request.cell else None
        pixels = request_pixels(request, cell)
        limit = self.settings.max_request_pixels
        if pixels > limit:
            raise PayloadTooLargeError(
                f"the scene's views have {pixels / 1e6:.1f} megapixels together, over the "
                f"{limit / 1e6:.1f} a request may have (--max-request-megapixels)"
            )
        future = place.submit(self._detect, request, cell, deadline=deadline, pixels=pixels)
        self.metrics.in_flight.set(self.queue.in_flight)
        future.add_done_callback(lambda _: self.metrics.in_flight.set(self.queue.in_flight))
        return future

    def _detect(
        self, request: DetectRequest, cell: Cell | None, deadline: float | None = None
    ) -> Detection:
        response, trace = self.detector.detect_traced(request, cell, deadline)
        return Detection(request, response, trace, cell)

    def feedback(self, report: FeedbackRequest) -> FeedbackResponse:
        """Store what the robot did with a grasp; UnknownRequestError, RequestError (a rank
        not returned) or StorageUnavailableError when it cannot."""
        stored = self.records.feedback(report)
        self.metrics.pick(stored)
        log.info(
            "feedback",
            extra={
                "request_id": stored.request_id,
                "rank": stored.rank,
                "cell": stored.cell,
                "outcome": stored.outcome,
                "replaced": stored.replaced,
            },
        )
        return stored

    def record(
        self,
        interface: str,
        request_id: str,
        started: float,
        detection: Detection | None = None,
        error: GraspdError | None = None,
        cell: str = "",
        outcome: str | None = None,
    ) -> None:
        """Metrics, the pick record and one log line per request: the detection, the error,
        or an `outcome` that is neither (CLIENT_DISCONNECTED); none of them is an internal
        error."""
        seconds = time.perf_counter() - started
        if detection is not None:
            response = detection.response
            self.metrics.ok(interface, seconds, response.timings_ms)
            self.records.record(
                interface,
                detection.request,
                detection.cell,
                response,
                detection.trace,
                seconds * 1000,
            )
            log.info(
                "detect",
                extra={
                    "interface": interface,
                    "request_id": response.request_id,
                    "cell": cell,
                    "outcome": "ok",
                    "grasps": len(response.grasps),
                    "ms": round(seconds * 1000, 1),
                },
            )
            if response.bin.suspect:
                log.warning(
                    "bin fit suspect",
                    extra={
                        "interface": interface,
                        "request_id": response.request_id,
                        "cell": cell,
                        "confidence": response.bin.confidence,
                        "warning": next(
                            w for w in response.warnings if w.startswith(BIN_FIT_SUSPECT)
                        ),
                    },
                )
        else:
            kind = outcome or (error.kind if error is not None else ErrorKind.INTERNAL).value
            self.metrics.error(interface, kind)
            log.info(
                "detect",
                extra={
                    "interface": interface,
                    "request_id": request_id,
                    "cell": cell,
                    "outcome": kind,
                    "error": str(error),
                    "ms": round(seconds * 1000, 1),
                },
            )

    def warm_up(self) -> None:
        """One detection on the bundled sample scene (first-call costs paid before ready)."""
        from service.client import load_request
        from service.core.scene import sample_scene_dir

        if self.settings.warmup:
            request = load_request(sample_scene_dir(), DetectOptions(), "warm-up")
            start = time.perf_counter()
            response = self.detector.detect(request, None)
            best = response.grasps[0] if response.grasps else None
            log.info(
                "warm-up on the bundled sample scene",
                extra={
                    "ms": round((time.perf_counter() - start) * 1000, 1),
                    "grasps": len(response.grasps),
                    "best": None
                    if best is None
                    else f"{best.end_effector} {best.score:.3f} at "
                    f"{best.poses.bin.position.model_dump()} (bin frame)",
                    "scorers": {k: v.model_dump() for k, v in response.scorers.items()},
                },
            )
        self.ready.set()
