"""The HTTP interface (FastAPI): POST /v1/detect (JSON with base64 images, or a multipart
upload of scene.json and its image files), POST /v1/feedback, GET /v1/stats,
/v1/requests/{id}, /v1/models and /v1/cells, the open /healthz, /readyz and /metrics, and the
console (service.console). Routes only translate: the GraspService does the work.

Every error answers `{"error": {"kind", "message"}}` with its kind's HTTP status
(service.core.errors.ErrorKind); a client's mistake is never a 500.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Annotated

from fastapi import APIRouter, Depends, FastAPI, Path, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse, RedirectResponse, Response
from pydantic import BaseModel, Field
from sqlalchemy.exc import SQLAlchemyError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from service.api.headers import API_KEY_HEADER, presented_key
from service.api.schemas import (
    DetectOptions,
    DetectRequest,
    DetectResponse,
    Error,
    ErrorResponse,
    FeedbackRequest,
    FeedbackResponse,
    ScorerInfo,
    Stats,
)
from service.console.routes import ROOT as CONSOLE_ROOT
from service.console.routes import ConsoleBackend, create_console
from service.core.errors import (
    DeadlineExceededError,
    ErrorKind,
    GraspdError,
    PayloadTooLargeError,
    UnauthenticatedError,
    UnknownRequestError,
)
from service.core.scene import SceneSpec
from service.grasping.model_card import ModelCard
from service.records.summary import RequestSummary
from service.serve.cells import CellEntry
from service.serve.grasp_service import CLIENT_DISCONNECTED, GraspService
from service.serve.http_requests import read_request, timeout_s

log = logging.getLogger("graspd.api")

DETECT_PATH = "/v1/detect"
"""The detect route, which the admission middleware guards before any routing."""
CLIENT_CLOSED_REQUEST = 499
"""Status of a request whose client left before its body was read (nobody receives it)."""
RETRY_AFTER_S = 1
"""What a busy answer's Retry-After header tells the client to wait: about one detection."""


class Health(BaseModel):
    status: str


class Models(BaseModel):
    """Which scorer runs per end effector, and the cards of the networks loaded."""

    scorers: dict[str, ScorerInfo]
    cards: dict[str, ModelCard]


class Cells(BaseModel):
    """The cell profiles loaded from the server's --cells folder."""

    folder: str = Field(description="the --cells folder; empty when none was given")
    cells: list[CellEntry]


def error_response(kind: ErrorKind, message: str) -> JSONResponse:
    """The body and status of an error of `kind` (busy: with Retry-After)."""
    body = ErrorResponse(error=Error(kind=kind, message=message))
    headers = {"Retry-After": str(RETRY_AFTER_S)} if kind is ErrorKind.BUSY else None
    return JSONResponse(body.model_dump(mode="json"), status_code=kind.http_status, headers=headers)


ERROR_RESPONSES = {
    status: {
        "model": ErrorResponse,
        "description": "; ".join(
            f"{k.value}: {k.when}" for k in ErrorKind if k.http_status == status
        ),
    }
    for status in sorted(
        {k.http_status for k in ErrorKind if k not in (ErrorKind.INTERNAL, ErrorKind.UNREACHABLE)}
    )
}
"""The OpenAPI error responses, from the one list of kinds (a 500 is never a designed answer)."""


def get_service(request: Request) -> GraspService:
    return request.app.state.service


Service = Annotated[GraspService, Depends(get_service)]


def require_api_key(request: Request, service: Service) -> None:
    """Refuse the request unless it brings the configured key (none configured: all pass)."""
    if not service.authorized(presented_key(request.headers)):
        error = UnauthenticatedError(f"missing or wrong API key (header {API_KEY_HEADER})")
        service.record("http", "", time.perf_counter(), error=error)
        raise error


DETECT_BODY = {
    "required": True,
    "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/DetectRequest"}},
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "properties": {
                    "scene": {
                        "type": "string",
                        "format": "binary",
                        "description": "scene.json; may be left out when a cell is named",
                    },
                    "options": {"type": "string", "description": "DetectOptions as JSON"},
                    "request_id": {"type": "string"},
                    "cell": {"type": "string", "description": "a cell of GET /v1/cells"},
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
"""The detect request body in both of its forms, for the OpenAPI document."""


health = APIRouter(tags=["health"])
detection = APIRouter(
    tags=["detect"], dependencies=[Depends(require_api_key)], responses=ERROR_RESPONSES
)


@health.get("/healthz", response_model=Health)
async def healthz() -> Health:
    """The process is up."""
    return Health(status="ok")


@health.get(
    "/readyz",
    response_model=Health,
    responses={503: {"model": Health, "description": "still loading or shutting down"}},
)
async def readyz(service: Service) -> Response:
    """The models are loaded and warmed up: requests will be served."""
    if service.ready.is_set():
        return JSONResponse({"status": "ready"})
    return JSONResponse({"status": "not ready"}, status_code=503)


@health.get("/metrics", response_class=Response)
async def metrics(service: Service) -> Response:
    """Prometheus metrics: requests, latency per stage, errors by kind."""
    return Response(
        service.metrics.exposition(), media_type="text/plain; version=0.0.4; charset=utf-8"
    )


@detection.get("/v1/models", response_model=Models)
async def models(service: Service) -> Models:
    """The scorer of each end effector and the model cards of the loaded networks."""
    detector = service.detector
    return Models(scorers=detector.scorers(), cards={e: m.card for e, m in detector.models.items()})


@detection.get("/v1/cells", response_model=Cells)
async def cells(service: Service) -> Cells:
    """The cell profiles this server serves (--cells), read again when their files change; a
    file that is invalid says why, and its last valid version (if any) is still served."""
    return Cells(folder=str(service.cells.folder or ""), cells=service.cells.entries())


@detection.post("/v1/feedback", response_model=FeedbackResponse)
def feedback(report: FeedbackRequest, service: Service) -> FeedbackResponse:
    """What the robot did with one grasp of an answered request: picked, dropped, missed,
    collision or not_attempted. A second report of the same grasp replaces the first. 404
    unknown_request for a request id not recorded (or past --retention-days); 503
    storage_unavailable while the database cannot be had (detection goes on)."""
    return service.feedback(report)


@detection.get("/v1/stats", response_model=Stats)
def stats(
    service: Service,
    cell: Annotated[str | None, Query(max_length=64, description="one cell only")] = None,
    hours: Annotated[
        float | None, Query(gt=0, le=87_600, description="the last hours only (default: all kept)")
    ] = None,
) -> Stats:
    """Per cell and per scorer of each end effector: requests, pick reports by outcome, the
    success rate (picked over attempts) with its 95 % Wilson interval, latency percentiles."""
    window_s = (hours or service.settings.retention_days * 24) * 3600
    return service.records.store().stats(time.time() - window_s, cell)


@detection.get("/v1/requests/{request_id}", response_model=RequestSummary)
def request_summary(
    request_id: Annotated[str, Path(max_length=128)], service: Service
) -> RequestSummary:
    """What was recorded of an answered request: its grasps (bin frame), bin fit, timings,
    scorers, warnings and why candidates were dropped."""
    summary = service.records.store().summary(request_id)
    if summary is None:
        raise UnknownRequestError(
            f"request_id {request_id!r}: no answered request of that id is recorded"
        )
    return summary


@detection.post(
    DETECT_PATH,
    response_model=DetectResponse,
    response_model_exclude_none=True,
    openapi_extra={"requestBody": DETECT_BODY},
)
async def detect(request: Request, service: Service) -> Response:
    """Ranked grasps for one scene.

    JSON: a DetectRequest (scene.json as `scene`, images base64 by file name). Multipart:
    a part `scene` (scene.json), optional parts `options` (DetectOptions as JSON),
    `request_id` and `cell`, and one file part per image, named as scene.json names it. A
    request naming its `cell` may leave the scene out and send only the images its profile
    names. Header
    X-Timeout-Ms: how long the caller waits (capped by the server's timeout). A full server
    waits up to --busy-wait-s for a place, then answers 503, before reading the body."""
    started = time.perf_counter()
    request_id = cell = ""
    deadline, place = request.state.deadline, request.state.place  # set by _Admission
    try:
        detect_request = await read_request(request, service.settings.max_request_bytes)
        request_id, cell = detect_request.request_id, detect_request.cell
        future = service.submit(place, detect_request, deadline)
        try:
            detection = await asyncio.wait_for(
                asyncio.wrap_future(future), timeout=max(deadline - time.monotonic(), 0.0)
            )
        except TimeoutError:
            raise DeadlineExceededError("the request's deadline passed") from None
    except GraspdError as exc:
        service.record("http", request_id, started, error=exc, cell=cell)
        raise
    except ClientDisconnect:
        service.record("http", request_id, started, cell=cell, outcome=CLIENT_DISCONNECTED)
        return Response(status_code=CLIENT_CLOSED_REQUEST)
    except Exception:
        log.exception("internal error", extra={"request_id": request_id})
        service.record("http", request_id, started, cell=cell)
        return error_response(ErrorKind.INTERNAL, "internal error (logged by the server)")
    service.record("http", request_id, started, detection=detection, cell=cell)
    body = detection.response.model_dump_json(exclude_none=True)
    return Response(body, media_type="application/json")


class _Admission:
    """ASGI middleware, before any routing. A detect request's deadline starts here, and its
    place in the queue is taken here, before its body is read (GraspService.reserve: a full
    server has it wait up to --busy-wait-s, then answers 503). A body over `limit` bytes
    (declared or streamed) is refused with 413."""

    def __init__(self, app, limit: int, service: GraspService) -> None:
        self.app, self.limit, self.service = app, limit, service

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        too_large = f"request body over the limit of {self.limit} bytes (--max-request-mb)"
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            response = error_response(ErrorKind.PAYLOAD_TOO_LARGE, too_large)
            return await response(scope, receive, send)
        received = 0

        async def limited():
            nonlocal received
            message = await receive()
            received += len(message.get("body", b""))
            if received > self.limit:
                raise PayloadTooLargeError(too_large)
            return message

        if scope["method"] != "POST" or scope["path"] != DETECT_PATH:
            return await self.app(scope, limited, send)
        request = Request(scope)
        if not self.service.authorized(presented_key(request.headers)):  # its 401 needs no place
            return await self.app(scope, limited, send)
        try:
            deadline = self.service.deadline(timeout_s(request))
            place = await self.service.reserve_async(deadline)
        except GraspdError as exc:
            self.service.record("http", "", time.perf_counter(), error=exc)
            return await error_response(exc.kind, str(exc))(scope, receive, send)
        scope.setdefault("state", {}).update(deadline=deadline, place=place)
        with place:
            return await self.app(scope, limited, send)


STARLETTE_KINDS = {401: ErrorKind.UNAUTHENTICATED, 413: ErrorKind.PAYLOAD_TOO_LARGE}
"""Kinds of the errors Starlette raises itself (unknown paths, methods, ...: invalid_request)."""


def create_app(service: GraspService) -> FastAPI:
    """The FastAPI app over a GraspService."""
    app = FastAPI(
        title="graspd",
        version="1",
        description="Grasp detection for industrial bin picking: RGB-D scenes in, ranked 6-DoF "
        "suction and two-finger grasps out. Units: metres and radians; quaternions (x, y, z, w).",
    )
    app.state.service = service
    app.add_middleware(_Admission, limit=service.settings.max_request_bytes, service=service)
    app.include_router(health)
    app.include_router(detection)
    app.include_router(create_console(_console_backend(service)))

    @app.get("/", include_in_schema=False)
    async def home() -> RedirectResponse:
        return RedirectResponse(CONSOLE_ROOT)

    @app.exception_handler(SQLAlchemyError)
    async def storage_error(_request: Request, exc: SQLAlchemyError) -> JSONResponse:
        log.error("pick-record database failed", extra={"error": str(exc)[:300]})
        return error_response(
            ErrorKind.STORAGE_UNAVAILABLE,
            f"the pick-record database failed: {str(exc).splitlines()[0][:200]}",
        )

    @app.exception_handler(GraspdError)
    async def graspd_error(_request: Request, exc: GraspdError) -> JSONResponse:
        return error_response(exc.kind, str(exc))

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return error_response(ErrorKind.INVALID_REQUEST, "; ".join(map(_problem, exc.errors())))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        kind = STARLETTE_KINDS.get(exc.status_code, ErrorKind.INVALID_REQUEST)
        response = error_response(kind, str(exc.detail))
        response.status_code = exc.status_code
        response.headers.update(exc.headers or {})
        return response

    app.openapi = lambda: _openapi(app)
    return app


def _problem(error: dict) -> str:
    """One validation problem, naming where it is (`rank: ...`, `query.hours: ...`)."""
    where = [str(p) for p in error.get("loc", ()) if p != "body"]
    return f"{'.'.join(where)}: {error.get('msg')}" if where else str(error.get("msg"))


def _console_backend(service: GraspService) -> ConsoleBackend:
    """What the console reads from this server."""
    settings = service.settings
    return ConsoleBackend(
        store=service.records.store,
        profiles=lambda: [
            (e.name, f"{e.container}; {e.pose}" if e.loaded else f"not served: {e.error}")
            for e in service.cells.entries()
        ],
        authorized=service.authorized,
        key_required=settings.api_key is not None,
        retention_days=settings.retention_days,
        cells_folder=settings.cells,
        max_request_pixels=settings.max_request_pixels,
    )


def _openapi(app: FastAPI) -> dict:
    """FastAPI's document, with the schemas of the detect body and of the scene."""
    if app.openapi_schema is None:
        schema = get_openapi(
            title=app.title, version=app.version, description=app.description, routes=app.routes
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
