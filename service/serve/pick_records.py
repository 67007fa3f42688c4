"""The server's side of the pick records (service.records): checks the data folder at start-up,
writes each answered request off the detection path (one writer thread, a bounded queue),
stores feedback, and says why when the database cannot be had. Detection never waits for it
and never fails because of it."""

from __future__ import annotations

import logging
import os
import queue
import shutil
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

from sqlalchemy.exc import SQLAlchemyError

from service.api.schemas import DetectRequest, DetectResponse, FeedbackRequest, FeedbackResponse
from service.core.cell import Cell, Recording
from service.core.errors import GraspdError, StorageUnavailableError
from service.grasping.detector import DetectionTrace, scene_spec
from service.records.store import PendingRecord, RecordStore
from service.records.summary import RequestSummary, encode_cloud, recorded_grasp
from service.serve.settings import ServerSettings

log = logging.getLogger("graspd.records")

DATABASE_FILE = "graspd.sqlite3"
"""The SQLite file under --data-dir."""
PENDING_RECORDS = 256
"""Answered requests waiting to be written; beyond it records are dropped (and counted), so a
slow database can never hold the requests' memory."""
PENDING_IMAGE_BYTES = 256 * 1024 * 1024
"""Image files (of requests whose policy keeps them) waiting to be written, at most; beyond it
records are dropped (and counted) too."""
FEEDBACK_WAITS_S = 5.0
"""Feedback for a request still waiting to be written waits this long for it (a robot may
report before the writer has caught up)."""
RECONNECT_S = 30.0
"""An unreachable database is tried again at most this often."""
PURGE_EVERY_S = 3600.0
"""How often records past their retention are deleted."""
SECONDS_PER_DAY = 86_400.0


class StorageStartupError(GraspdError):
    """The data folder cannot hold the database: the server does not start."""


def local_database_url(data_dir: Path, min_free_mb: float) -> str:
    """The SQLite URL under `data_dir`, after making sure the folder exists, is writable and
    has `min_free_mb` free; StorageStartupError saying which is not so."""
    try:
        data_dir.mkdir(parents=True, exist_ok=True)
        probe = data_dir / f".write-test-{os.getpid()}"
        probe.write_bytes(b"graspd")
        probe.unlink()
    except OSError as exc:
        raise StorageStartupError(
            f"--data-dir {data_dir}: cannot write there ({exc.strerror or exc}); give a "
            "writable folder (GRASPD_DATA_DIR) for the pick-record database"
        ) from None
    free_mb = shutil.disk_usage(data_dir).free / 1e6
    if free_mb < min_free_mb:
        raise StorageStartupError(
            f"--data-dir {data_dir}: {free_mb:.0f} MB free, under --min-free-disk-mb "
            f"{min_free_mb:g}; free some space or point --data-dir elsewhere"
        )
    return f"sqlite:///{(data_dir / DATABASE_FILE).resolve()}"


@dataclass(frozen=True)
class Answered:
    """An answered request, as the writer gets it: its image files only when its policy keeps
    them (so a queued record holds no more memory than it will write)."""

    interface: str
    request: DetectRequest
    cell: Cell | None
    response: DetectResponse
    trace: DetectionTrace
    latency_ms: float
    at: float
    """Unix seconds."""
    policy: Recording
    image_bytes: int
    """Of the request's image files, kept or not."""

    @property
    def keeps_images(self) -> bool:
        return self.policy.images and self.image_bytes <= self.policy.max_image_mb * 1e6

    def record(self) -> PendingRecord:
        """Its summary, its compressed points and the images its policy keeps."""
        request, response, trace = self.request, self.response, self.trace
        images, note, scene = {}, "", None
        if self.keeps_images:
            images = dict(request.images)
            scene = scene_spec(request, self.cell).model_dump(mode="json", exclude_none=True)
        elif not self.policy.images:
            note = (
                "not kept: the cell's profile does not ask (recording.images)"
                if self.cell is not None
                else "not kept: the server runs without --record-images"
            )
        else:
            note = (
                f"not kept: {self.image_bytes / 1e6:.1f} MB, over recording.max_image_mb "
                f"{self.policy.max_image_mb:g}"
            )
        summary = RequestSummary(
            request_id=response.request_id,
            cell=request.cell,
            created_at=self.at,
            interface=self.interface,
            latency_ms=round(self.latency_ms, 1),
            grasps=[
                recorded_grasp(rank, g, None if sent.pick_rate is None else sent.pick_rate.rate)
                for rank, (g, sent) in enumerate(
                    zip(trace.grasps, response.grasps, strict=True), start=1
                )
            ],
            bin=response.bin,
            bin_size_m=tuple(float(v) for v in trace.bin_size_m),
            T_world_bin=[[round(float(v), 6) for v in row] for row in trace.T_world_bin],
            timings_ms=response.timings_ms,
            scorers=response.scorers,
            warnings=response.warnings,
            dropped=trace.dropped,
            scene=scene,
            images=sorted(images),
            images_note=note,
        )
        expires = self.at + self.policy.scene_retention_days * SECONDS_PER_DAY
        return PendingRecord(summary, encode_cloud(trace), images, expires)


class Recorder:
    """Writes records, answers feedback; `unavailable` says why there is no database now."""

    def __init__(self, settings: ServerSettings, on_dropped=None) -> None:
        self.settings = settings
        self.on_dropped = on_dropped or (lambda reason: None)
        self.unavailable = ""
        self._store: RecordStore | None = None
        self._tried_at = 0.0
        self._lock = threading.Lock()
        if settings.database_url is None:
            url = local_database_url(settings.data_dir, settings.min_free_disk_mb)
            try:
                self._store = RecordStore(url)
            except SQLAlchemyError as exc:
                raise StorageStartupError(f"--data-dir {settings.data_dir}: {exc}") from None
        else:
            self._url = settings.database_url
            self._connect()
        self._queue: queue.SimpleQueue[tuple[Answered, int] | None] = queue.SimpleQueue()
        self._pending: dict[str, int] = {}
        self._pending_bytes = 0
        self._written = threading.Condition()
        self._writer = threading.Thread(target=self._write, name="records", daemon=True)
        self._writer.start()

    @property
    def where(self) -> str:
        """The database, without any password in its URL."""
        if self.settings.database_url is None:
            return str(self.settings.data_dir / DATABASE_FILE)
        from sqlalchemy.engine import make_url

        return make_url(self.settings.database_url).render_as_string(hide_password=True)

    def _connect(self) -> None:
        self._tried_at = time.monotonic()
        try:
            self._store = RecordStore(self._url)
            self.unavailable = ""
            log.info("pick-record database connected", extra={"database": self.where})
        except Exception as exc:  # any driver's failure: the database is simply not there
            self.unavailable = f"{type(exc).__name__}: {exc}".splitlines()[0]
            log.error(
                "pick-record database unavailable: detection goes on, feedback answers 503",
                extra={"database": self.where, "error": self.unavailable},
            )

    def store(self) -> RecordStore:
        """The database; StorageUnavailableError (after one more try, at most every
        RECONNECT_S) when it cannot be had."""
        with self._lock:
            if self._store is None and time.monotonic() - self._tried_at >= RECONNECT_S:
                self._connect()
            if self._store is None:
                raise StorageUnavailableError(
                    f"the pick-record database ({self.where}) is unavailable: {self.unavailable}"
                )
            return self._store

    def record(
        self,
        interface: str,
        request: DetectRequest,
        cell: Cell | None,
        response: DetectResponse,
        trace: DetectionTrace,
        latency_ms: float,
    ) -> None:
        """Queue an answered request for the writer, which builds and writes its record;
        dropped (and counted) when PENDING_RECORDS or PENDING_IMAGE_BYTES are reached. Never
        raises and does no work of its own: a record is not worth delaying an answer."""
        policy = cell.profile.recording if cell else Recording(images=self.settings.record_images)
        size = sum(len(b) for b in request.images.values())
        answered = Answered(
            interface, request, cell, response, trace, latency_ms, time.time(), policy, size
        )
        if not answered.keeps_images:
            answered = replace(answered, request=request.model_copy(update={"images": {}}))
        kept = size if answered.keeps_images else 0
        with self._written:
            if (
                len(self._pending) >= PENDING_RECORDS
                or self._pending_bytes + kept > PENDING_IMAGE_BYTES
            ):
                self.on_dropped("queue_full")
                return
            self._pending[response.request_id] = self._pending.get(response.request_id, 0) + 1
            self._pending_bytes += kept
        self._queue.put((answered, kept))

    def _done(self, request_id: str, kept: int) -> None:
        with self._written:
            self._pending_bytes -= kept
            left = self._pending.get(request_id, 1) - 1
            if left:
                self._pending[request_id] = left
            else:
                self._pending.pop(request_id, None)
            self._written.notify_all()

    def _write(self) -> None:
        """The writer: records as they come, and a purge at start and every PURGE_EVERY_S."""
        purged_at = -PURGE_EVERY_S
        while True:
            if time.monotonic() - purged_at >= PURGE_EVERY_S:
                purged_at = time.monotonic()
                self._purge()
            try:
                item = self._queue.get(timeout=PURGE_EVERY_S)
            except queue.Empty:
                continue
            if item is None:
                return
            answered, kept = item
            request_id = answered.response.request_id
            try:
                self.store().add_request(answered.record())
            except (GraspdError, SQLAlchemyError) as exc:
                log.warning(
                    "pick record not written",
                    extra={"request_id": request_id, "error": str(exc)[:300]},
                )
                self.on_dropped("database")
            except Exception:
                log.exception("pick record not built", extra={"request_id": request_id})
                self.on_dropped("error")
            finally:
                self._done(request_id, kept)

    def _purge(self) -> None:
        try:
            requests, scenes = self.store().purge(
                time.time(),
                self.settings.retention_days * SECONDS_PER_DAY,
                self.settings.stats_retention_days * SECONDS_PER_DAY,
            )
        except (GraspdError, SQLAlchemyError) as exc:
            log.warning("pick records not purged", extra={"error": str(exc)[:300]})
            return
        if requests or scenes:
            log.info("pick records purged", extra={"requests": requests, "scenes": scenes})

    def feedback(self, report: FeedbackRequest) -> FeedbackResponse:
        """Store a report (after its request, if it is still being written)."""
        with self._written:
            self._written.wait_for(
                lambda: report.request_id not in self._pending, timeout=FEEDBACK_WAITS_S
            )
        store = self.store()
        try:
            return store.add_feedback(report)
        except SQLAlchemyError as exc:
            log.error("feedback not stored", extra={"error": str(exc)[:300]})
            raise StorageUnavailableError(
                f"the pick-record database ({self.where}) could not store it: "
                f"{str(exc).splitlines()[0][:200]}"
            ) from None

    def wait_written(self, timeout_s: float) -> bool:
        """Wait until every queued record is written (or dropped); False on timeout."""
        with self._written:
            return self._written.wait_for(lambda: not self._pending, timeout=timeout_s)

    def close(self) -> None:
        """Write what is queued, then stop."""
        self._queue.put(None)
        self._writer.join(timeout=10)
        if self._store is not None:
            self._store.close()
