"""The one list of error kinds, with the HTTP status, gRPC code and command-line exit status of
each, the exceptions that carry them, and how a JSON message's problems are named. Both servers,
the client and the CLIs read them here."""

from __future__ import annotations

import json
from enum import StrEnum
from typing import TypeVar

from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)

EXIT_REFUSED, EXIT_BIN_NOT_FOUND, EXIT_FAILED = 2, 3, 4
"""Exit statuses of the commands: the scene, request or option refused; no bin found; the
server busy, unreachable or failing (and anything else that went wrong)."""


BIN_FIT_SUSPECT = "bin_fit_suspect"
"""First word of the warning an answer carries when its bin fit may be wrong (a confidence
between LocalizationConfig.min_confidence and suspect_confidence, or a rival placement); the
response's `bin.suspect` says the same."""


class ErrorKind(StrEnum):
    """An error kind: its wire name, HTTP status, gRPC status code name and exit status."""

    def __new__(cls, name: str, http_status: int, grpc_code: str, exit_status: int, when: str):
        kind = str.__new__(cls, name)
        kind._value_ = name
        kind.http_status, kind.grpc_code, kind.exit_status, kind.when = (
            http_status,
            grpc_code,
            exit_status,
            when,
        )
        return kind

    INVALID_SCENE = (
        "invalid_scene",
        400,
        "INVALID_ARGUMENT",
        EXIT_REFUSED,
        "undecodable images, colour and depth of different sizes, wrong depth dtype, absurd "
        "intrinsics, NaN or Infinity, scene.json fields missing or mistyped, JSON nested too "
        "deeply, an image not uploaded, a pickled .npy or one whose header lies",
    )
    INVALID_REQUEST = (
        "invalid_request",
        422,
        "INVALID_ARGUMENT",
        EXIT_REFUSED,
        "malformed JSON, multipart or protobuf, unknown or mistyped fields, options out of range",
    )
    BIN_NOT_FOUND = (
        "bin_not_found",
        422,
        "FAILED_PRECONDITION",
        EXIT_BIN_NOT_FOUND,
        "no bin localized (all-zero or NaN depth, no rim in view, ...)",
    )
    UNKNOWN_CELL = (
        "unknown_cell",
        404,
        "NOT_FOUND",
        EXIT_REFUSED,
        "the request names a cell the server has no valid profile for (GET /v1/cells lists them)",
    )
    UNKNOWN_REQUEST = (
        "unknown_request",
        404,
        "NOT_FOUND",
        EXIT_REFUSED,
        "pick feedback for a request id the server has no record of (never answered here, or "
        "older than --retention-days)",
    )
    PAYLOAD_TOO_LARGE = (
        "payload_too_large",
        413,
        "RESOURCE_EXHAUSTED",
        EXIT_FAILED,
        "a request body over the server's limit, or views with more pixels together than a "
        "request may have",
    )
    BUSY = (
        "busy",
        503,
        "RESOURCE_EXHAUSTED",
        EXIT_FAILED,
        "every worker running and the queue full (after a short wait for a place), the "
        "server's pixel budget taken, every gRPC stream taken; or the server starting or "
        "stopping",
    )
    STORAGE_UNAVAILABLE = (
        "storage_unavailable",
        503,
        "UNAVAILABLE",
        EXIT_FAILED,
        "pick feedback or statistics asked for while the pick-record database cannot be "
        "reached or written (detection goes on; the server's log says why)",
    )
    DEADLINE_EXCEEDED = (
        "deadline_exceeded",
        504,
        "DEADLINE_EXCEEDED",
        EXIT_FAILED,
        "past the request's deadline (the work stops at its next checkpoint)",
    )
    UNAUTHENTICATED = (
        "unauthenticated",
        401,
        "UNAUTHENTICATED",
        EXIT_FAILED,
        "the server wants an API key and the request lacks it or brings a wrong one",
    )
    INTERNAL = (
        "internal",
        500,
        "INTERNAL",
        EXIT_FAILED,
        "a fault of the server (logged there), never a client's mistake",
    )
    UNREACHABLE = (
        "unreachable",
        503,
        "UNAVAILABLE",
        EXIT_FAILED,
        "client side only: no graspd server answered at that address",
    )


def grpc_failure_kind(code_name: str, details: str, sent: str | None) -> ErrorKind:
    """The kind of a failed gRPC call: the one the server sent (its trailing metadata), else that
    of the channel's or grpcio's own refusal, which carries none (server unreachable, the
    caller's deadline, the message-size and concurrent-call limits)."""
    try:
        return ErrorKind(sent)
    except ValueError:
        pass
    if code_name == "UNAVAILABLE":  # the server sends its own storage_unavailable's kind
        return ErrorKind.UNREACHABLE
    if code_name == "RESOURCE_EXHAUSTED":
        too_large = "larger than max" in details
        return ErrorKind.PAYLOAD_TOO_LARGE if too_large else ErrorKind.BUSY
    return next((k for k in ErrorKind if k.grpc_code == code_name), ErrorKind.INTERNAL)


SHOWN_VALUE_CHARS = 80
"""Longest value an error message quotes: enough to recognise it, never a whole body."""


def _shorten(value) -> str:
    if isinstance(value, (str, bytes)) and len(value) > SHOWN_VALUE_CHARS:
        return f"{value[:SHOWN_VALUE_CHARS]!r}... ({len(value)} long)"
    return repr(value)


def describe_validation_error(exc: ValidationError) -> str:
    """One line naming each invalid field (`views[0].intrinsics.fx`), what was wrong and,
    for scalars, the value given."""
    problems = []
    for err in exc.errors():
        loc = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err["loc"]).lstrip(".")
        msg = err["msg"].removeprefix("Value error, ")
        got = err.get("input")
        shown = "" if isinstance(got, (dict, list)) or got is None else f" (got {_shorten(got)})"
        problems.append(f"{loc or '(top level)'}: {msg}{shown}")
    return "; ".join(problems)


def load_json(raw: bytes | str, where: str, error: type[GraspdError]):
    """JSON text parsed; `error` naming `where` when it is not JSON or is nested too deeply
    for the parser (a 10 000-deep array is a client's mistake, not a fault of the server)."""
    try:
        return json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{where}: not valid JSON ({exc})") from exc
    except RecursionError:
        raise error(f"{where}: JSON nested too deeply to be a scene or options") from None


def parse_json_model(
    raw: bytes | str | dict, where: str, model: type[M], error: type[GraspdError]
) -> M:
    """`model` validated from JSON text (or an already parsed object); `error` (a GraspdError)
    naming `where`, the field and the problem."""
    if not isinstance(raw, dict):
        raw = load_json(raw, where, error)
    if not isinstance(raw, dict):
        raise error(f"{where}: expected a JSON object, got {type(raw).__name__}")
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        raise error(f"{where}: {describe_validation_error(exc)}") from exc


class GraspdError(Exception):
    """Base of every error graspd reports; a fault of its own unless a subclass says otherwise."""

    kind: ErrorKind = ErrorKind.INTERNAL


class SceneError(GraspdError):
    """A scene is malformed: names the file, the field and what was expected."""

    kind = ErrorKind.INVALID_SCENE


class RequestError(GraspdError):
    """A request is malformed (missing or mistyped fields, options out of range)."""

    kind = ErrorKind.INVALID_REQUEST


class CellProfileError(GraspdError):
    """A cell profile file is malformed: names the file, the field and what was expected."""

    kind = ErrorKind.INVALID_REQUEST


class UnknownCellError(GraspdError):
    """A request names a cell the server has no valid profile for."""

    kind = ErrorKind.UNKNOWN_CELL


class BinNotFoundError(GraspdError):
    """No bin of the requested size could be localized with enough confidence."""

    kind = ErrorKind.BIN_NOT_FOUND


class PayloadTooLargeError(GraspdError):
    """A request body over the configured limit."""

    kind = ErrorKind.PAYLOAD_TOO_LARGE


class BusyError(GraspdError):
    """Every worker is busy and the queue is full: try again shortly."""

    kind = ErrorKind.BUSY


class DeadlineExceededError(GraspdError):
    """The request's deadline passed before its answer was ready."""

    kind = ErrorKind.DEADLINE_EXCEEDED


class UnauthenticatedError(GraspdError):
    """The server wants an API key and the request brought none or a wrong one."""

    kind = ErrorKind.UNAUTHENTICATED


class UnknownRequestError(GraspdError):
    """Pick feedback names a request id the server has no record of."""

    kind = ErrorKind.UNKNOWN_REQUEST


class StorageUnavailableError(GraspdError):
    """The pick-record database cannot be reached or written."""

    kind = ErrorKind.STORAGE_UNAVAILABLE
