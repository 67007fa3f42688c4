"""`graspd serve`: one process serving HTTP (uvicorn) and gRPC over one detector and one
bounded work queue; settings, start-up (models, warm-up on the bundled sample), graceful stop."""

from __future__ import annotations

import hmac
import logging
import threading
import time
from concurrent.futures import Future
from pathlib import Path
from typing import Literal

import uvicorn
from pydantic import BaseModel, ConfigDict, Field, field_validator

from service.api.schemas import DetectOptions, DetectRequest, DetectResponse
from service.core.errors import GraspdError
from service.grasping.detector import Detector, Policy
from service.serve.grpc_server import create_grpc_server, mark_serving
from service.serve.http_server import create_app
from service.serve.job_queue import JobQueue
from service.serve.metrics import Metrics

log = logging.getLogger("graspd.server")


class ServerSettings(BaseModel):
    """Everything `graspd serve` can be told; each is a flag and an environment variable."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    host: str = Field("0.0.0.0", description="address both servers listen on")
    http_port: int = Field(8080, ge=0, le=65535, description="HTTP port (0: any free port)")
    grpc_port: int = Field(50051, ge=0, le=65535, description="gRPC port (0: any free port)")
    models: Path = Field(Path("models"), description="folder of ONNX models and their cards")
    suction_scorer: Policy = Field(
        "auto", description="auto (the network when its card is there), model, or baseline"
    )
    gripper_scorer: Policy = Field(
        "baseline",
        description="as --suction-scorer; baseline by default because the shipped gripper "
        "network scores below it on top-1 (README, Models)",
    )
    num_points: int | None = Field(
        None,
        ge=64,
        le=65536,
        description="points sampled per scene (default: as many as the loaded networks were "
        "trained on, from their cards; 2048 without any)",
    )
    api_key: str | None = Field(None, description="required in X-API-Key / x-api-key when set")
    workers: int = Field(2, ge=1, le=64, description="detections running at once")
    queue: int = Field(16, ge=0, le=10000, description="requests waiting beyond the workers")
    threads: int = Field(0, ge=0, le=256, description="onnxruntime threads per session (0: all)")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="onnxruntime device")
    max_request_mb: float = Field(32.0, gt=0, description="largest request body accepted")
    request_timeout_s: float = Field(
        10.0, gt=0, description="deadline of a request that brings none"
    )
    grace_s: float = Field(10.0, ge=0, description="on SIGTERM, time left to in-flight requests")
    grpc_tls_cert: Path | None = Field(None, description="PEM certificate: gRPC over TLS")
    grpc_tls_key: Path | None = Field(None, description="PEM private key of the certificate")
    grpc_tls_client_ca: Path | None = Field(
        None, description="PEM CA: require client certificates signed by it (mutual TLS)"
    )
    warmup: bool = Field(True, description="detect on the bundled sample scene before ready")
    log_level: Literal["debug", "info", "warning", "error"] = "info"

    @field_validator("api_key")
    @classmethod
    def _empty_key_is_none(cls, key: str | None) -> str | None:
        return key or None

    @property
    def max_request_bytes(self) -> int:
        return int(self.max_request_mb * 1024 * 1024)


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
        self.queue = JobQueue(settings.workers, settings.queue)

    def authorized(self, key: str | None) -> bool:
        """True when no key is configured or `key` is it."""
        expected = self.settings.api_key
        return expected is None or (
            key is not None and hmac.compare_digest(key.encode(), expected.encode())
        )

    def deadline(self, timeout_s: float | None) -> float:
        """time.monotonic() deadline of a request that allows `timeout_s` (None: the default)."""
        limit = self.settings.request_timeout_s
        return time.monotonic() + (limit if timeout_s is None else min(timeout_s, limit))

    def submit(self, request: DetectRequest, deadline: float) -> Future:
        """Queue a detection; raises BusyError at once when the queue is full."""
        future = self.queue.submit(self.detector.detect, request, deadline=deadline)
        self.metrics.in_flight.set(self.queue.in_flight)
        future.add_done_callback(lambda _: self.metrics.in_flight.set(self.queue.in_flight))
        return future

    def record(
        self,
        interface: str,
        request_id: str,
        started: float,
        response: DetectResponse | None = None,
        error: GraspdError | None = None,
    ) -> None:
        """Metrics and one log line per request."""
        seconds = time.perf_counter() - started
        if response is not None:
            self.metrics.ok(interface, seconds, response.timings_ms)
            log.info(
                "detect",
                extra={
                    "interface": interface,
                    "request_id": response.request_id,
                    "outcome": "ok",
                    "grasps": len(response.grasps),
                    "ms": round(seconds * 1000, 1),
                },
            )
        else:
            kind = error.kind if error is not None else "internal"
            self.metrics.error(interface, kind)
            log.info(
                "detect",
                extra={
                    "interface": interface,
                    "request_id": request_id,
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
            response = self.detector.detect(request)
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


class Servers:
    """HTTP and gRPC over one GraspService, started and stopped together."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self.service = GraspService(settings)
        self.grpc, self.grpc_port = create_grpc_server(self.service)
        self.app = create_app(self.service)
        self.http = uvicorn.Server(
            uvicorn.Config(
                self.app,
                host=settings.host,
                port=settings.http_port,
                log_config=None,
                timeout_graceful_shutdown=settings.grace_s,
                access_log=False,
            )
        )
        self._http_thread = threading.Thread(target=self.http.run, name="http", daemon=True)

    @property
    def http_port(self) -> int:
        """The HTTP port bound (the asked one, or the free one found for 0)."""
        return self.http.servers[0].sockets[0].getsockname()[1]

    def start(self) -> None:
        """Bind both, warm up, become ready; returns once both accept requests."""
        self.grpc.start()
        self._http_thread.start()
        while not self.http.started:
            if not self._http_thread.is_alive():
                raise RuntimeError(
                    f"the HTTP server did not start on port {self.settings.http_port}"
                )
            time.sleep(0.02)
        self.service.warm_up()
        mark_serving(self.grpc)
        log.info(
            "serving",
            extra={
                "http": f"http://{self.settings.host}:{self.http_port}",
                "grpc": f"{self.settings.host}:{self.grpc_port}",
                "scorers": {k: v.scorer for k, v in self.service.detector.scorers().items()},
            },
        )

    def stop(self) -> None:
        """Stop accepting, let in-flight requests finish (up to grace_s), then exit."""
        log.info("shutting down", extra={"grace_s": self.settings.grace_s})
        self.service.ready.clear()
        mark_serving(self.grpc, False)
        grpc_done = self.grpc.stop(self.settings.grace_s)
        self.http.should_exit = True
        self._http_thread.join(self.settings.grace_s + 5)
        grpc_done.wait(self.settings.grace_s + 5)
        self.service.queue.shutdown()
        log.info("stopped")
