"""The gRPC interface (graspd.v1, proto/graspd/v1/graspd.proto): Detect, DetectStream,
Feedback, the standard health service and server reflection. Requests are validated by the
same pydantic schemas as HTTP ones (service.api.proto_convert). An error answers its kind's
status code (service.core.errors.ErrorKind), details "KIND: message", and the kind in the
trailing metadata `graspd-error-kind`; in a stream, a result carrying the error."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from concurrent import futures

import grpc
from google.protobuf.message import DecodeError
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from service.api.headers import API_KEY_METADATA, ERROR_KIND_METADATA
from service.api.pb.graspd.v1 import graspd_pb2
from service.api.proto_convert import from_proto, parse_proto, to_proto
from service.api.schemas import DetectRequest, DetectResponse, FeedbackRequest
from service.core.errors import BusyError, DeadlineExceededError, ErrorKind, GraspdError
from service.serve.grasp_service import GraspService

log = logging.getLogger("graspd.grpc")

SERVICE_NAME = graspd_pb2.DESCRIPTOR.services_by_name["Graspd"].full_name


def abort(context: grpc.ServicerContext, kind: ErrorKind, message: str) -> None:
    """End the call with the status code of `kind` and the kind in the trailing metadata."""
    context.set_trailing_metadata(((ERROR_KIND_METADATA, kind.value),))
    context.abort(getattr(grpc.StatusCode, kind.grpc_code), f"{kind.value}: {message}")


KEEPALIVE_TIME_MS = 60_000
"""The server pings a connection idle this long, so that a PLC gateway gone without closing its
streams (power cut, cable pulled) is noticed."""
KEEPALIVE_TIMEOUT_MS = 20_000
"""A ping unanswered this long closes the connection and cancels its calls."""
MIN_CLIENT_PING_INTERVAL_MS = 10_000
"""Clients may ping this often (their keepalive) without being told they ping too much."""
HEALTH_THREADS = 4
"""gRPC threads beyond what detection calls and streams may hold, so that health checks and
reflection are answered while every worker, waiting place and stream is taken."""


class _Streams:
    """The open DetectStreams: at most `limit` at once, and one that sends nothing for
    `idle_s` is cancelled, so idle streams cannot hold the server's threads."""

    def __init__(self, limit: int, idle_s: float) -> None:
        self.limit, self.idle_s = limit, idle_s
        self._last: dict[grpc.ServicerContext, float] = {}
        self._lock = threading.Lock()
        self._watchdog: threading.Thread | None = None

    def open(self, context: grpc.ServicerContext) -> None:
        with self._lock:
            if len(self._last) >= self.limit:
                raise BusyError(
                    f"{self.limit} streams are open (--max-streams); close one or retry shortly"
                )
            self._last[context] = time.monotonic()
            if self._watchdog is None:
                self._watchdog = threading.Thread(
                    target=self._watch, name="grpc-idle-streams", daemon=True
                )
                self._watchdog.start()

    def touch(self, context: grpc.ServicerContext) -> None:
        with self._lock:
            if context in self._last:
                self._last[context] = time.monotonic()

    def close(self, context: grpc.ServicerContext) -> None:
        with self._lock:
            self._last.pop(context, None)

    def _watch(self) -> None:
        while True:
            time.sleep(min(1.0, self.idle_s / 4))
            now = time.monotonic()
            with self._lock:
                idle = [c for c, last in self._last.items() if now - last > self.idle_s]
                for context in idle:
                    self._last.pop(context)
            for context in idle:
                log.info("idle stream cancelled", extra={"idle_s": self.idle_s})
                context.cancel()


class _Servicer:
    """graspd.v1.Graspd over wire bytes: the servicer parses each request itself, so that bytes
    that are not a DetectRequest get INVALID_ARGUMENT saying so, not grpcio's INTERNAL."""

    def __init__(self, service: GraspService) -> None:
        self.service = service
        self.streams = _Streams(service.settings.max_streams, service.settings.stream_idle_s)

    def _run(self, raw: bytes, context: grpc.ServicerContext, interface: str) -> DetectResponse:
        started = time.perf_counter()
        request_id = cell = ""
        try:
            deadline = self.service.deadline(context.time_remaining())
            with self.service.reserve(deadline) as place:
                message = parse_proto(raw, graspd_pb2.DetectRequest)
                request_id, cell = message.request_id, message.cell
                request = from_proto(message, DetectRequest)
                future = self.service.submit(place, request, deadline)
            try:
                detection = future.result(timeout=max(deadline - time.monotonic(), 0.0))
            except futures.TimeoutError:
                raise DeadlineExceededError("the request's deadline passed") from None
        except GraspdError as exc:
            self.service.record(interface, request_id, started, error=exc, cell=cell)
            raise
        except Exception as exc:
            log.exception("internal error", extra={"request_id": request_id})
            self.service.record(interface, request_id, started, cell=cell)
            raise GraspdError("internal error (logged by the server)") from exc
        self.service.record(interface, request_id, started, detection=detection, cell=cell)
        return detection.response

    def Detect(self, request, context):  # noqa: N802 (the proto's method name)
        try:
            return to_proto(self._run(request, context, "grpc"), graspd_pb2.DetectResponse)
        except GraspdError as exc:
            abort(context, exc.kind, str(exc))

    def Feedback(self, raw, context):  # noqa: N802 (the proto's method name)
        try:
            report = from_proto(parse_proto(raw, graspd_pb2.FeedbackRequest), FeedbackRequest)
            stored = self.service.feedback(report)
        except GraspdError as exc:
            abort(context, exc.kind, str(exc))
        return to_proto(stored, graspd_pb2.FeedbackResponse)

    def DetectStream(  # noqa: N802 (the proto's method name)
        self, request_iterator, context
    ) -> Iterator[graspd_pb2.StreamResult]:
        try:
            self.streams.open(context)
        except BusyError as exc:
            abort(context, exc.kind, str(exc))
        try:
            for raw in request_iterator:
                self.streams.touch(context)
                yield self._stream_result(raw, context)
                self.streams.touch(context)
        finally:
            self.streams.close(context)

    def _stream_result(self, raw: bytes, context: grpc.ServicerContext) -> graspd_pb2.StreamResult:
        try:
            response = self._run(raw, context, "grpc_stream")
        except GraspdError as exc:
            return graspd_pb2.StreamResult(
                request_id=_request_id(raw),
                error=graspd_pb2.Error(kind=exc.kind.value, message=str(exc)),
            )
        return graspd_pb2.StreamResult(
            request_id=response.request_id,
            result=to_proto(response, graspd_pb2.DetectResponse),
        )


def _request_id(raw: bytes) -> str:
    """The request_id of a request's bytes, or "" when they are not a DetectRequest."""
    try:
        return graspd_pb2.DetectRequest.FromString(raw).request_id
    except DecodeError:
        return ""


def _handlers(servicer: _Servicer) -> grpc.GenericRpcHandler:
    """graspd.v1.Graspd's methods, taking wire bytes (no request deserializer)."""
    return grpc.method_handlers_generic_handler(
        SERVICE_NAME,
        {
            "Detect": grpc.unary_unary_rpc_method_handler(
                servicer.Detect, response_serializer=graspd_pb2.DetectResponse.SerializeToString
            ),
            "DetectStream": grpc.stream_stream_rpc_method_handler(
                servicer.DetectStream,
                response_serializer=graspd_pb2.StreamResult.SerializeToString,
            ),
            "Feedback": grpc.unary_unary_rpc_method_handler(
                servicer.Feedback,
                response_serializer=graspd_pb2.FeedbackResponse.SerializeToString,
            ),
        },
    )


class _ApiKey(grpc.ServerInterceptor):
    """Refuses graspd.v1 calls without the key; health and reflection stay open."""

    def __init__(self, service: GraspService) -> None:
        self.service = service

    def intercept_service(self, continuation, handler_call_details):
        if not handler_call_details.method.startswith(f"/{SERVICE_NAME}/"):
            return continuation(handler_call_details)
        metadata = dict(handler_call_details.invocation_metadata or ())
        if self.service.authorized(metadata.get(API_KEY_METADATA)):
            return continuation(handler_call_details)

        def refuse(_request, context):
            abort(
                context,
                ErrorKind.UNAUTHENTICATED,
                f"missing or wrong API key (metadata {API_KEY_METADATA})",
            )

        if handler_call_details.method.endswith("/DetectStream"):
            return grpc.stream_stream_rpc_method_handler(refuse)
        return grpc.unary_unary_rpc_method_handler(refuse)


def create_grpc_server(service: GraspService) -> tuple[grpc.Server, int]:
    """The gRPC server (not started) and the port it bound."""
    settings = service.settings
    limit = settings.max_request_bytes
    # A Detect call holds a thread while it is queued or running (at most workers + queue of
    # them) and while it waits for a place (--busy-wait-s, at most as many again; the rest are
    # refused at once), a stream holds one while it is open (at most max_streams); the
    # HEALTH_THREADS beyond them answer health and reflection whatever detection is doing.
    places = settings.workers + settings.queue
    threads = 2 * places + settings.max_streams + HEALTH_THREADS
    server = grpc.server(
        futures.ThreadPoolExecutor(max_workers=threads, thread_name_prefix="grpc"),
        interceptors=[_ApiKey(service)],
        maximum_concurrent_rpcs=threads,  # beyond it: RESOURCE_EXHAUSTED, not an endless wait
        options=[
            ("grpc.max_receive_message_length", limit),
            ("grpc.max_send_message_length", limit),
            ("grpc.keepalive_time_ms", KEEPALIVE_TIME_MS),
            ("grpc.keepalive_timeout_ms", KEEPALIVE_TIMEOUT_MS),
            ("grpc.http2.min_ping_interval_without_data_ms", MIN_CLIENT_PING_INTERVAL_MS),
        ],
    )
    server.add_generic_rpc_handlers((_handlers(_Servicer(service)),))
    health_servicer = health.HealthServicer()
    health_servicer.set("", health_pb2.HealthCheckResponse.NOT_SERVING)
    health_servicer.set(SERVICE_NAME, health_pb2.HealthCheckResponse.NOT_SERVING)
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    server.health_servicer = health_servicer
    reflection.enable_server_reflection(
        (SERVICE_NAME, health.SERVICE_NAME, reflection.SERVICE_NAME), server
    )
    address = f"{settings.host}:{settings.grpc_port}"
    if settings.grpc_tls_cert is not None:
        if settings.grpc_tls_key is None:
            raise ValueError("--grpc-tls-cert needs --grpc-tls-key")
        client_ca = (
            settings.grpc_tls_client_ca.read_bytes() if settings.grpc_tls_client_ca else None
        )
        credentials = grpc.ssl_server_credentials(
            [(settings.grpc_tls_key.read_bytes(), settings.grpc_tls_cert.read_bytes())],
            root_certificates=client_ca,
            require_client_auth=client_ca is not None,
        )
        port = server.add_secure_port(address, credentials)
    else:
        port = server.add_insecure_port(address)
    if port == 0:
        raise RuntimeError(f"gRPC could not bind {address}")
    return server, port


def mark_serving(server: grpc.Server, serving: bool = True) -> None:
    """Set the standard health status of the server and of graspd.v1.Graspd."""
    status = (
        health_pb2.HealthCheckResponse.SERVING
        if serving
        else health_pb2.HealthCheckResponse.NOT_SERVING
    )
    for name in ("", SERVICE_NAME):
        server.health_servicer.set(name, status)
