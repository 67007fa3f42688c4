"""The settings of `graspd serve`, defined once: field, flag, environment variable, default."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from service.core.config import DEFAULT_NUM_POINTS, ScorerPolicy

PEAK_BYTES_PER_PIXEL = 135
"""Peak memory a detection grows by per pixel of its views (decoded images, point clouds,
normals): 130 and 134 measured on one 4096x3072 and one 2048x1536 view; 130 for two
4096x3072 requests at once (benchmarks/load.py --memory 26)."""
MEMORY_SHARE_FOR_IMAGES = 0.5
"""Share of the memory the requests admitted at once may use: the rest is the models, the
bodies waiting in the queue and the machine's other work."""
CGROUP_MEMORY_LIMIT = Path("/sys/fs/cgroup/memory.max")
"""A container's memory limit (cgroup v2; "max" where there is none)."""


class ServerSettings(BaseSettings):
    """Everything `graspd serve` can be told: each field is also the flag `--NAME` and the
    environment variable `GRASPD_NAME` (service.cli.options)."""

    model_config = SettingsConfigDict(env_prefix="GRASPD_", extra="forbid", frozen=True)

    host: str = Field("0.0.0.0", description="address both servers listen on")
    http_port: int = Field(8080, ge=0, le=65535, description="HTTP port (0: any free port)")
    grpc_port: int = Field(50051, ge=0, le=65535, description="gRPC port (0: any free port)")
    models: Path = Field(Path("models"), description="folder of ONNX models and their cards")
    cells: Path | None = Field(
        None,
        description="folder of cell profiles (NAME.json, made by `graspd cell init`), reloaded "
        "without a restart; requests name theirs in `cell`",
    )
    suction_scorer: ScorerPolicy = Field(
        "auto",
        description="auto (the network when its card is there), model (the network or refuse "
        "to start), hybrid (the network's score times the baseline's, when its card is there), "
        "baseline, or random (a control for graspd-eval picks, never for a cell)",
    )
    gripper_scorer: ScorerPolicy = Field(
        "hybrid",
        description="as --suction-scorer; hybrid by default: the shipped gripper network times "
        "the baseline picked 83.3 / 73.0 % on Test 1 / Test 2 against the baseline's 71.3 / "
        "71.0 (the second within the intervals) and the network's 88.0 / 63.0 "
        "(docs/picks.md; README, Scorers)",
    )
    num_points: int | None = Field(
        None,
        ge=64,
        le=65536,
        description="points sampled per scene when no network is loaded (default "
        f"{DEFAULT_NUM_POINTS}); a loaded network's card sets it, and another value is refused",
    )
    api_key: str | None = Field(None, description="required in X-API-Key / x-api-key when set")
    workers: int = Field(2, ge=1, le=64, description="detections running at once")
    queue: int = Field(16, ge=0, le=10000, description="requests waiting beyond the workers")
    busy_wait_s: float = Field(
        1.0,
        ge=0,
        description="a detect request finding every place taken waits this long for one "
        "(within its deadline; at most as many wait as there are places) before it is "
        "refused as busy: a client retrying at once then asks about once a second, not "
        "hundreds of times, and the storm no longer delays the answers",
    )
    max_streams: int = Field(
        32, ge=1, le=10000, description="gRPC DetectStreams open at once (one per PLC gateway)"
    )
    stream_idle_s: float = Field(
        300.0, gt=0, description="a gRPC stream that sends nothing this long is cancelled"
    )
    threads: int = Field(0, ge=0, le=256, description="onnxruntime threads per session (0: all)")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="onnxruntime device")
    max_request_mb: float = Field(32.0, gt=0, description="largest request body accepted")
    max_request_megapixels: float | None = Field(
        None,
        gt=0,
        description="most pixels a request's views may have together, read from the image "
        "headers before decoding (default: --megapixels-in-flight / --workers)",
    )
    megapixels_in_flight: float | None = Field(
        None,
        gt=0,
        description="most pixels of all requests running or waiting together (default: "
        f"{MEMORY_SHARE_FOR_IMAGES:g} of the memory of the machine or container, at "
        f"{PEAK_BYTES_PER_PIXEL} bytes a pixel)",
    )
    request_timeout_s: float = Field(
        10.0, gt=0, description="deadline of a request that brings none"
    )
    grace_s: float = Field(10.0, ge=0, description="on SIGTERM, time left to in-flight requests")
    grpc_tls_cert: Path | None = Field(None, description="PEM certificate: gRPC over TLS")
    grpc_tls_key: Path | None = Field(None, description="PEM private key of the certificate")
    grpc_tls_client_ca: Path | None = Field(
        None, description="PEM CA: require client certificates signed by it (mutual TLS)"
    )
    data_dir: Path = Field(
        Path("graspd-data"),
        description="folder of the pick-record database (SQLite, graspd.sqlite3) unless "
        "--database-url names another; checked at start-up: created, writable, with free space",
    )
    database_url: str | None = Field(
        None,
        description="SQLAlchemy URL of the pick-record database, e.g. postgresql://... for "
        "several replicas; unreachable at start-up or later: detection goes on, feedback "
        "answers 503 and the log says why",
    )
    retention_days: float = Field(
        30.0,
        gt=0,
        le=3650,
        description="request summaries older than this are deleted (feedback for them is then "
        "refused as unknown)",
    )
    stats_retention_days: float = Field(
        365.0,
        gt=0,
        le=36500,
        description="the statistics' rows (a few hundred bytes a request and a report) older "
        "than this are deleted",
    )
    record_images: bool = Field(
        False,
        description="keep the uploaded images of requests that name no cell (a cell's profile "
        "says for its own: recording.images); for the console's pictures",
    )
    min_free_disk_mb: float = Field(
        200.0,
        ge=0,
        description="--data-dir must have this much free at start-up: a nearly full disk is "
        "refused then, not found out by a failing write later",
    )
    warmup: bool = Field(True, description="detect on the bundled sample scene before ready")
    log_level: Literal["debug", "info", "warning", "error"] = "info"

    @field_validator("api_key")
    @classmethod
    def _key_not_empty(cls, key: str | None) -> str | None:
        if key is not None and not key.strip():
            raise ValueError(
                "empty: give the key clients must send, or leave --api-key (GRASPD_API_KEY) "
                "out to serve without one"
            )
        return key

    @property
    def max_request_bytes(self) -> int:
        return int(self.max_request_mb * 1024 * 1024)

    @property
    def pixels_in_flight(self) -> int:
        """The server's pixel budget: as set, or derived from the memory there is."""
        if self.megapixels_in_flight is not None:
            return int(self.megapixels_in_flight * 1e6)
        return int(MEMORY_SHARE_FOR_IMAGES * memory_bytes() / PEAK_BYTES_PER_PIXEL)

    @property
    def max_request_pixels(self) -> int:
        """A request's pixel budget: as set (never over the server's), or the server's shared
        by the workers."""
        if self.max_request_megapixels is not None:
            return min(int(self.max_request_megapixels * 1e6), self.pixels_in_flight)
        return self.pixels_in_flight // self.workers


def memory_bytes() -> int:
    """The memory this process may use: the machine's, or its container's limit if lower."""
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    try:
        limit = CGROUP_MEMORY_LIMIT.read_text().strip()
    except OSError:
        return total
    return min(total, int(limit)) if limit.isdigit() else total
