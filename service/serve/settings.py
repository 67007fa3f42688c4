"""The settings of `graspd serve`, defined once: field, flag, environment variable, default."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from service.core.config import DEFAULT_NUM_POINTS, ScorerPolicy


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
        description="auto (the network when its card is there), model, baseline, or random (a "
        "control for graspd-eval picks, never for a cell)",
    )
    gripper_scorer: ScorerPolicy = Field(
        "baseline",
        description="as --suction-scorer; baseline by default: the shipped gripper network "
        "finds no gripper grasp on one of the two real scenes, where the baseline does, and "
        "costs 50-60 ms more a request, for a lead on generated scenes within the intervals "
        "(docs/picks.md)",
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
