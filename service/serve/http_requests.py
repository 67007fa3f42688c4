"""Reading a DetectRequest off an HTTP request: a JSON body (images base64) or a multipart upload
(scene.json and its image files as parts), and the caller's X-Timeout-Ms header."""

from __future__ import annotations

from fastapi import Request
from pydantic import ValidationError
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from service.api.headers import TIMEOUT_HEADER
from service.api.schemas import DetectOptions, DetectRequest
from service.core.errors import (
    GraspdError,
    RequestError,
    SceneError,
    describe_validation_error,
    load_json,
)


def timeout_s(request: Request) -> float | None:
    """Seconds the caller will wait (X-Timeout-Ms), or None when it does not say."""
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


async def read_request(request: Request, limit: int) -> DetectRequest:
    """The DetectRequest of a JSON or multipart body; RequestError or SceneError saying what is
    wrong where."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type == "application/json":
        body = await request.body()
        try:
            return DetectRequest.model_validate_json(body)
        except ValidationError as exc:
            raise RequestError(f"request body: {describe_validation_error(exc)}") from exc
    if content_type == "multipart/form-data":
        return await read_multipart(request, limit)
    raise RequestError(
        f"Content-Type {content_type or '(none)'}: expected application/json or multipart/form-data"
    )


async def read_multipart(request: Request, limit: int) -> DetectRequest:
    """A multipart upload: part `scene` (scene.json; may be left out when `cell` is given),
    optional `options`, `request_id` and `cell`, and one file part per image named as
    scene.json (or the cell's profile) names it."""
    try:
        form = await request.form(max_files=64, max_fields=64, max_part_size=limit)
    except (GraspdError, ClientDisconnect):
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
    cell = fields.pop("cell", "")
    if scene_raw is None and not cell:
        raise RequestError(
            "multipart body: no part named 'scene' (the scene.json file) and no 'cell'"
        )
    scene = (
        None if scene_raw is None else load_json(scene_raw, "part 'scene' (scene.json)", SceneError)
    )
    if scene is not None and not isinstance(scene, dict):
        raise SceneError(
            f"part 'scene' (scene.json): expected a JSON object, got {type(scene).__name__}"
        )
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
            request_id=fields.pop("request_id", ""),
            scene=scene,
            images=parts,
            options=options,
            cell=cell,
        )
    except ValidationError as exc:
        raise RequestError(f"multipart body: {describe_validation_error(exc)}") from exc
