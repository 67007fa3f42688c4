"""One list of error kinds: the README's table says what the enumeration holds, every code is
a real one, and gRPC failures without a graspd kind get the right one."""

from __future__ import annotations

import re
from pathlib import Path

import grpc
import pytest

from service.core.errors import ErrorKind, GraspdError, grpc_failure_kind

README = Path(__file__).resolve().parent.parent / "README.md"


def test_the_readme_table_is_the_enumeration():
    rows = re.findall(r"^\| `(\w+)` \| (\d{3}|-) \| `(\w+)` \| (\d) \|", README.read_text(), re.M)
    assert rows, "README has no error table"
    table = {kind: (status, code, int(exit_status)) for kind, status, code, exit_status in rows}
    expected = {
        k.value: (
            "-" if k is ErrorKind.UNREACHABLE else str(k.http_status),
            k.grpc_code,
            k.exit_status,
        )
        for k in ErrorKind
    }
    assert table == expected


def test_every_kind_has_real_codes():
    for kind in ErrorKind:
        assert isinstance(getattr(grpc.StatusCode, kind.grpc_code), grpc.StatusCode)
        assert 400 <= kind.http_status < 600
    assert GraspdError().kind is ErrorKind.INTERNAL  # no error reaches a client without a kind


@pytest.mark.parametrize(
    ("code", "details", "sent", "kind"),
    [
        ("INVALID_ARGUMENT", "invalid_scene: ...", "invalid_scene", ErrorKind.INVALID_SCENE),
        ("INVALID_ARGUMENT", "invalid_request: ...", "invalid_request", ErrorKind.INVALID_REQUEST),
        ("UNAVAILABLE", "failed to connect to all addresses", None, ErrorKind.UNREACHABLE),
        ("DEADLINE_EXCEEDED", "Deadline Exceeded", None, ErrorKind.DEADLINE_EXCEEDED),
        ("RESOURCE_EXHAUSTED", "Received message larger than max (1 vs. 0)", None,
         ErrorKind.PAYLOAD_TOO_LARGE),
        ("RESOURCE_EXHAUSTED", "Concurrent RPC limit exceeded!", None, ErrorKind.BUSY),
        ("UNKNOWN", "Exception calling application", None, ErrorKind.INTERNAL),
        ("INTERNAL", "x", "not-a-kind", ErrorKind.INTERNAL),
    ],
)  # fmt: skip
def test_grpc_failures_get_their_kind(code, details, sent, kind):
    assert grpc_failure_kind(code, details, sent) is kind
