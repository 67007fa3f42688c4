"""Names both sides of the wire agree on besides the messages: HTTP headers and gRPC metadata."""

from collections.abc import Mapping

API_KEY_HEADER = "X-API-Key"
"""HTTP header carrying the API key (`Authorization: Bearer KEY` works too)."""
TIMEOUT_HEADER = "X-Timeout-Ms"
"""Optional HTTP header: milliseconds the caller will wait (capped by the server's)."""
API_KEY_METADATA = "x-api-key"
"""gRPC metadata carrying the API key."""
ERROR_KIND_METADATA = "graspd-error-kind"
"""gRPC trailing metadata carrying the kind of a failed call (service.core.errors.ErrorKind)."""


def presented_key(headers: Mapping[str, str]) -> str | None:
    """The API key an HTTP request's headers bring (X-API-Key, or Authorization: Bearer)."""
    auth = headers.get("authorization", "")
    return headers.get(API_KEY_HEADER) or (auth[7:] if auth.lower().startswith("bearer ") else None)
