"""A small client for integrators: send a scene folder to a graspd server over HTTP or gRPC
and get the validated `DetectResponse` back; a refusal raises ClientError with the same error
kind (service.core.errors.ErrorKind) over either transport. Imports neither open3d nor
onnxruntime.

    from service.client import GraspdClient
    client = GraspdClient("http://127.0.0.1:8080")        # or "grpc://127.0.0.1:50051"
    response = client.detect("path/to/scene", DetectOptions(end_effectors=["suction"]))
    best = response.grasps[0].poses.world
    in_cell = client.detect(load_request("path/to/images", cell="line-3"))  # a commissioned cell
    client.feedback(response.request_id, rank=1, outcome="picked")  # what the robot did
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from pathlib import Path
from typing import TypeVar
from urllib.parse import urlparse

from pydantic import BaseModel

from service.api.headers import API_KEY_HEADER, API_KEY_METADATA, ERROR_KIND_METADATA
from service.api.schemas import (
    DetectOptions,
    DetectRequest,
    DetectResponse,
    ErrorResponse,
    FeedbackRequest,
    FeedbackResponse,
    PickOutcome,
)
from service.core.errors import ErrorKind, GraspdError, grpc_failure_kind
from service.core.scene import SCENE_FILE, parse_scene_spec

M = TypeVar("M", bound=BaseModel)


class ClientError(GraspdError):
    """The server refused a request, or could not be reached: the error's kind and message, and
    the transport's own status (HTTP status, or gRPC status code name) where there was one."""

    def __init__(self, kind: ErrorKind, message: str, status: int | str | None = None) -> None:
        super().__init__(f"{kind.value}: {message}")
        self.kind, self.message, self.status = kind, message, status


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".npy")
"""The files a folder without scene.json sends for its cell: the image formats a scene takes."""


def load_request(
    folder: str | Path,
    options: DetectOptions | None = None,
    request_id: str = "",
    cell: str = "",
) -> DetectRequest:
    """A DetectRequest carrying a scene folder's scene.json and the images it names; for a
    `cell`, a folder without scene.json sends only its image files (the cell's profile names
    the ones it needs)."""
    folder = Path(folder)
    path = folder / SCENE_FILE
    if cell and not path.is_file():
        raw = None
        names = {p.name for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES}
    else:
        raw = json.loads(path.read_text())
        spec = parse_scene_spec(raw, str(path))
        names = {name for v in spec.views for name in (v.color, v.depth)}
    return DetectRequest(
        request_id=request_id,
        scene=raw,
        images={name: (folder / name).read_bytes() for name in sorted(names)},
        options=options or DetectOptions(),
        cell=cell,
    )


class GraspdClient:
    """One server, by URL: http(s)://host:port or grpc://host:port (grpcs:// for TLS)."""

    def __init__(
        self,
        url: str,
        api_key: str | None = None,
        timeout_s: float = 30.0,
        root_certificates: bytes | None = None,
    ) -> None:
        self.url, self.api_key, self.timeout_s = url.rstrip("/"), api_key, timeout_s
        parsed = urlparse(self.url)
        self.scheme = parsed.scheme
        if self.scheme not in ("http", "https", "grpc", "grpcs"):
            raise ValueError(f"{url}: expected http://, https://, grpc:// or grpcs://")
        self._channel = self._stub = None
        if self.scheme.startswith("grpc"):
            import grpc

            from service.api.pb.graspd.v1 import graspd_pb2_grpc

            target = parsed.netloc
            self._channel = (
                grpc.secure_channel(target, grpc.ssl_channel_credentials(root_certificates))
                if self.scheme == "grpcs"
                else grpc.insecure_channel(target)
            )
            self._stub = graspd_pb2_grpc.GraspdStub(self._channel)

    def detect(
        self, scene: str | Path | DetectRequest, options: DetectOptions | None = None
    ) -> DetectResponse:
        """Grasps for a scene folder (or a prepared request)."""
        request = scene if isinstance(scene, DetectRequest) else load_request(scene, options)
        return self._call("/v1/detect", "Detect", request, DetectResponse)

    def feedback(
        self, request_id: str, rank: int, outcome: PickOutcome, note: str = ""
    ) -> FeedbackResponse:
        """Tell the server what the robot did with grasp `rank` of the answer `request_id`."""
        report = FeedbackRequest(request_id=request_id, rank=rank, outcome=outcome, note=note)
        return self._call("/v1/feedback", "Feedback", report, FeedbackResponse)

    def _call(self, path: str, method: str, message: BaseModel, answer: type[M]) -> M:
        if self._stub is not None:
            return self._call_grpc(method, message, answer)
        return self._call_http(path, message, answer)

    def _call_http(self, path: str, message: BaseModel, answer: type[M]) -> M:
        headers = {"Content-Type": "application/json"}
        if self.api_key:
            headers[API_KEY_HEADER] = self.api_key
        http_request = urllib.request.Request(
            f"{self.url}{path}",
            data=message.model_dump_json(exclude_none=True).encode(),
            headers=headers,
            method="POST",
        )
        try:
            with urllib.request.urlopen(http_request, timeout=self.timeout_s) as reply:
                return answer.model_validate_json(reply.read())
        except urllib.error.HTTPError as exc:
            body = exc.read()
            try:
                error = ErrorResponse.model_validate_json(body).error
            except ValueError:
                text = f"{self.url} answered {exc.code}, not as a graspd server: {body[:200]!r}"
                raise ClientError(ErrorKind.UNREACHABLE, text, exc.code) from exc
            raise ClientError(error.kind, error.message, exc.code) from exc
        except urllib.error.URLError as exc:
            raise ClientError(ErrorKind.UNREACHABLE, f"{self.url}: {exc.reason}") from exc

    def _call_grpc(self, method: str, message: BaseModel, answer: type[M]) -> M:
        import grpc

        from service.api.pb.graspd.v1 import graspd_pb2
        from service.api.proto_convert import from_proto, to_proto

        metadata = [(API_KEY_METADATA, self.api_key)] if self.api_key else None
        try:
            reply = getattr(self._stub, method)(
                to_proto(message, getattr(graspd_pb2, type(message).__name__)),
                timeout=self.timeout_s,
                metadata=metadata,
            )
        except grpc.RpcError as exc:
            code, details = exc.code().name, exc.details() or ""
            sent = dict(exc.trailing_metadata() or ()).get(ERROR_KIND_METADATA)
            kind = grpc_failure_kind(code, details, sent)
            raise ClientError(kind, details.removeprefix(f"{kind.value}: "), code) from exc
        return from_proto(reply, answer)

    def close(self) -> None:
        if self._channel is not None:
            self._channel.close()

    def __enter__(self) -> GraspdClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
