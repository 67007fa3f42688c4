"""Errors the service reports to its callers, each with a kind the interfaces map to a status."""

from pydantic import ValidationError


def describe_validation_error(exc: ValidationError) -> str:
    """One line naming each invalid field (`views[0].intrinsics.fx`), what was wrong and,
    for scalars, the value given."""
    problems = []
    for err in exc.errors():
        loc = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err["loc"]).lstrip(".")
        msg = err["msg"].removeprefix("Value error, ")
        got = err.get("input")
        shown = "" if isinstance(got, (dict, list)) or got is None else f" (got {got!r})"
        problems.append(f"{loc or '(top level)'}: {msg}{shown}")
    return "; ".join(problems)


class GraspdError(Exception):
    """Base of every error caused by what a caller sent or by what the scene shows."""

    kind = "error"


class SceneError(GraspdError):
    """A scene is malformed: names the file, the field and what was expected."""

    kind = "invalid_scene"


class BinNotFoundError(GraspdError):
    """No bin of the requested size could be localized with enough confidence."""

    kind = "bin_not_found"


class RequestError(GraspdError):
    """A request is malformed (missing or mistyped fields, options out of range)."""

    kind = "invalid_request"


class BusyError(GraspdError):
    """Every worker is busy and the queue is full: try again shortly."""

    kind = "busy"


class DeadlineExceededError(GraspdError):
    """The request's deadline passed before its answer was ready."""

    kind = "deadline_exceeded"


HTTP_STATUS = {
    "invalid_scene": 400,
    "invalid_request": 422,
    "model_card": 500,
    "bin_not_found": 422,
    "busy": 503,
    "deadline_exceeded": 504,
    "unauthenticated": 401,
    "payload_too_large": 413,
    "internal": 500,
}
"""HTTP status of each error kind."""

GRPC_STATUS = {
    "invalid_scene": "INVALID_ARGUMENT",
    "invalid_request": "INVALID_ARGUMENT",
    "model_card": "INTERNAL",
    "bin_not_found": "FAILED_PRECONDITION",
    "busy": "RESOURCE_EXHAUSTED",
    "deadline_exceeded": "DEADLINE_EXCEEDED",
    "unauthenticated": "UNAUTHENTICATED",
    "payload_too_large": "RESOURCE_EXHAUSTED",
    "internal": "INTERNAL",
}
"""gRPC status code name of each error kind."""


class UnauthenticatedError(GraspdError):
    """The server wants an API key and the request brought none or a wrong one."""

    kind = "unauthenticated"


class PayloadTooLargeError(GraspdError):
    """A request body over the configured limit."""

    kind = "payload_too_large"
