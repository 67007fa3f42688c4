"""The HTTP interface (FastAPI): POST /v1/detect (JSON with base64 images, or a multipart
upload of scene.json and its image files), GET /healthz, /readyz, /v1/models, /metrics.

Every error answers `{"error": {"kind", "message"}}` with the status of its kind
(service.core.errors.HTTP_STATUS); a client's mistake is never a 500.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from typing import TYPE_CHECKING

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ValidationError
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.api.schemas import (
    DetectOptions,
    DetectRequest,
    DetectResponse,
    Error,
    ErrorResponse,
    ScorerInfo,
)
from service.core.errors import (
    HTTP_STATUS,
    BusyError,
    DeadlineExceededError,
    GraspdError,
    PayloadTooLargeError,
    RequestError,
    SceneError,
    UnauthenticatedError,
    describe_validation_error,
)
from service.core.scene import SceneSpec
from service.grasping.model_card import ModelCard

if TYPE_CHECKING:
    from service.serve.servers import GraspService

log = logging.getLogger("graspd.api")

TIMEOUT_HEADER = "X-Timeout-Ms"
"""Optional request header: milliseconds the caller will wait (capped by the server's)."""


class Health(BaseModel):
    status: str


class Models(BaseModel):
    """Which scorer runs per end effector, and the cards of the networks loaded."""

    scorers: dict[str, ScorerInfo]
    cards: dict[str, ModelCard]


def _error(kind: str, message: str) -> JSONResponse:
    body = ErrorResponse(error=Error(kind=kind, message=message))
    return JSONResponse(body.model_dump(), status_code=HTTP_STATUS.get(kind, 500))


class _BodyLimit:
    """ASGI middleware: a body over `limit` bytes (declared or streamed) is refused with 413."""

    def __init__(self, app, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        too_large = f"request body over the limit of {self.limit} bytes (--max-request-mb)"
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            return await _error("payload_too_large", too_large)(scope, receive, send)
        received = 0

        async def limited():
            nonlocal received
            message = await receive()
            received += len(message.get("body", b""))
            if received > self.limit:
                raise PayloadTooLargeError(too_large)
            return message

        return await self.app(scope, limited, send)


ERROR_RESPONSES = {
    status: {"model": ErrorResponse, "description": description}
    for status, description in (
        (400, "invalid scene: undecodable images, mismatched sizes, bad depth or intrinsics"),
        (401, "missing or wrong API key"),
        (413, "request body over the limit"),
        (422, "invalid request (fields missing or mistyped) or bin not found"),
        (503, "busy (queue full) or not ready yet"),
        (504, "deadline exceeded"),
    )
}


def create_app(service: GraspService) -> FastAPI:
    """The FastAPI app over a GraspService."""
    app = FastAPI(
        title="graspd",
        version="1",
        description="Grasp detection for industrial bin picking: RGB-D scenes in, ranked 6-DoF "
        "suction and two-finger grasps out. Units: metres and radians; quaternions (x, y, z, w).",
    )
    app.add_middleware(_BodyLimit, limit=service.settings.max_request_bytes)

    @app.exception_handler(GraspdError)
    async def graspd_error(_request: Request, exc: GraspdError) -> JSONResponse:
        return _error(exc.kind, str(exc))

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return _error("invalid_request", "; ".join(str(e.get("msg")) for e in exc.errors()))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        kind = {401: "unauthenticated", 413: "payload_too_large"}.get(
            exc.status_code, "invalid_request"
        )
        response = _error(kind, str(exc.detail))
        response.status_code = exc.status_code
        response.headers.update(exc.headers or {})
        return response

    def check_key(request: Request) -> None:
        auth = request.headers.get("authorization", "")
        key = request.headers.get("x-api-key") or (
            auth[7:] if auth.lower().startswith("bearer ") else None
        )
        if not service.authorized(key):
            raise UnauthenticatedError("missing or wrong API key (header X-API-Key)")

    @app.get("/healthz", response_model=Health, tags=["health"])
    async def healthz() -> Health:
        """The process is up."""
        return Health(status="ok")

    @app.get(
        "/readyz",
        response_model=Health,
        tags=["health"],
        responses={503: {"model": Health, "description": "still loading or shutting down"}},
    )
    async def readyz() -> Response:
        """The models are loaded and warmed up: requests will be served."""
        if service.ready.is_set():
            return JSONResponse({"status": "ready"})
        return JSONResponse({"status": "not ready"}, status_code=503)

    @app.get("/metrics", tags=["health"], response_class=Response)
    async def metrics() -> Response:
        """Prometheus metrics: requests, latency per stage, errors by kind."""
        return Response(
            service.metrics.exposition(),
            media_type="text/plain; version=0.0.4; charset=utf-8",
        )

    @app.get("/v1/models", response_model=Models, tags=["detect"], responses=ERROR_RESPONSES)
    async def models(request: Request) -> Models:
        """The scorer of each end effector and the model cards of the loaded networks."""
        check_key(request)
        detector = service.detector
        return Models(
            scorers=detector.scorers(),
            cards={e: m.card for e, m in detector.models.items()},
        )

    @app.post(
        "/v1/detect",
        tags=["detect"],
        response_model=DetectResponse,
        response_model_exclude_none=True,
        responses=ERROR_RESPONSES,
        openapi_extra={"requestBody": _request_body()},
    )
    async def detect(request: Request) -> Response:
        """Ranked grasps for one scene.

        JSON: a DetectRequest (scene.json as `scene`, images base64 by file name). Multipart:
        a part `scene` (scene.json), optional parts `options` (DetectOptions as JSON) and
        `request_id`, and one file part per image, named as scene.json names it. Header
        X-Timeout-Ms: how long the caller waits (capped by the server's timeout)."""
        started = time.perf_counter()
        request_id = ""
        try:
            check_key(request)
            if not service.ready.is_set():
                raise BusyError("the server is starting or stopping; retry shortly")
            detect_request = await _read_request(request, service.settings.max_request_bytes)
            request_id = detect_request.request_id
            deadline = service.deadline(_timeout_s(request))
            future = service.submit(detect_request, deadline)
            try:
                response = await asyncio.wait_for(
                    asyncio.wrap_future(future), timeout=max(deadline - time.monotonic(), 0.0)
                )
            except TimeoutError:
                raise DeadlineExceededError("the request's deadline passed") from None
        except GraspdError as exc:
            service.record("http", request_id, started, error=exc)
            raise
        except Exception:
            log.exception("internal error", extra={"request_id": request_id})
            service.record("http", request_id, started)
            return _error("internal", "internal error (logged by the server)")
        service.record("http", request_id, started, response=response)
        return Response(response.model_dump_json(exclude_none=True), media_type="application/json")

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
            )
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for model in (DetectRequest, DetectOptions, SceneSpec):
                body = model.model_json_schema(ref_template="#/components/schemas/{model}")
                components.update(body.pop("$defs", {}))
                components[model.__name__] = body
            # `scene` is validated as scene.json is (service.core.scene), after the request itself.
            components["DetectRequest"]["properties"]["scene"] = {
                "$ref": "#/components/schemas/SceneSpec",
                "description": "the content of scene.json (scene format v1)",
            }
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi
    return app


def _request_body() -> dict:
    return {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/DetectRequest"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["scene"],
                    "properties": {
                        "scene": {"type": "string", "format": "binary"},
                        "options": {"type": "string", "description": "DetectOptions as JSON"},
                        "request_id": {"type": "string"},
                    },
                    "additionalProperties": {
                        "type": "string",
                        "format": "binary",
                        "description": "an image file, named as scene.json names it",
                    },
                }
            },
        },
    }


def _timeout_s(request: Request) -> float | None:
    raw = request.headers.get(TIMEOUT_HEADER)
    if raw is None:
        return None
    try:
        ms = float(raw)
    except ValueError:
        raise RequestError(f"header {TIMEOUT_HEADER}: expected milliseconds, got {raw!r}") from None
    if not 0 < ms < 1e9:
        raise RequestError(f"header {TIMEOUT_HEADER}: expected a positive number, got {raw!r}")
    return ms / 1000.0


async def _read_request(request: Request, limit: int) -> DetectRequest:
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type == "application/json":
        body = await request.body()
        try:
            return DetectRequest.model_validate_json(body)
        except ValidationError as exc:
            raise RequestError(f"request body: {describe_validation_error(exc)}") from exc
    if content_type == "multipart/form-data":
        return await _read_multipart(request, limit)
    raise RequestError(
        f"Content-Type {content_type or '(none)'}: expected application/json or multipart/form-data"
    )


async def _read_multipart(request: Request, limit: int) -> DetectRequest:
    try:
        form = await request.form(max_files=64, max_fields=64, max_part_size=limit)
    except GraspdError:
        raise
    except StarletteHTTPException as exc:
        raise RequestError(f"multipart body: {exc.detail}") from exc
    except Exception as exc:  # the parser's own errors: a malformed body, whatever the kind
        raise RequestError(f"multipart body: not parseable ({type(exc).__name__}: {exc})") from exc
    parts: dict[str, bytes] = {}
    fields: dict[str, str] = {}
    for name, value in form.multi_items():
        if isinstance(value, UploadFile):
            parts[name] = await value.read()
        else:
            fields[name] = value
    scene_raw = parts.pop("scene", None)
    if scene_raw is None and "scene" in fields:
        scene_raw = fields.pop("scene").encode()
    if scene_raw is None:
        raise RequestError("multipart body: no part named 'scene' (the scene.json file)")
    try:
        scene = json.loads(scene_raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SceneError(f"part 'scene' (scene.json): not valid JSON ({exc})") from exc
    options_raw = fields.pop("options", None)
    if options_raw is None and "options" in parts:
        options_raw = parts.pop("options").decode(errors="replace")
    try:
        options = (
            DetectOptions()
            if options_raw is None
            else DetectOptions.model_validate_json(options_raw)
        )
        return DetectRequest(
            request_id=fields.pop("request_id", ""), scene=scene, images=parts, options=options
        )
    except ValidationError as exc:
        raise RequestError(f"multipart body: {describe_validation_error(exc)}") from exc
