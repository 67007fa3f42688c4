"""The gRPC interface (graspd.v1, proto/graspd/v1/graspd.proto): Detect, DetectStream, the
standard health service and server reflection. Requests are validated by the same pydantic
schemas as HTTP ones (service.api.proto_convert). An error answers its kind's status code
(service.core.errors.ErrorKind), details "KIND: message", and the kind in the trailing
metadata `graspd-error-kind`; in a stream, a result carrying the error."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from concurrent import futures

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from service.api.headers import API_KEY_METADATA, ERROR_KIND_METADATA
from service.api.pb.graspd.v1 import graspd_pb2, graspd_pb2_grpc
from service.api.proto_convert import from_proto, to_proto
from service.api.schemas import DetectRequest, DetectResponse
from service.core.errors import BusyError, DeadlineExceededError, ErrorKind, GraspdError
from service.serve.grasp_service import GraspService

log = logging.getLogger("graspd.grpc")

SERVICE_NAME = graspd_pb2.DESCRIPTOR.services_by_name["Graspd"].full_name


def abort(context: grpc.ServicerContext, kind: ErrorKind, message: str) -> None:
    """End the call with the status code of `kind` and the kind in the trailing metadata."""
    context.set_trailing_metadata(((ERROR_KIND_METADATA, kind.value),))
    context.abort(getattr(grpc.StatusCode, kind.grpc_code), f"{kind.value}: {message}")


class _Servicer(graspd_pb2_grpc.GraspdServicer):
    def __init__(self, service: GraspService) -> None:
        self.service = service

    def _run(
        self, message: graspd_pb2.DetectRequest, context: grpc.ServicerContext, interface: str
    ) -> DetectResponse:
        started = time.perf_counter()
        request_id, cell = message.request_id, message.cell
        try:
            if not self.service.ready.is_set():
                raise BusyError("the server is starting or stopping; retry shortly")
            request = from_proto(message, DetectRequest)
            deadline = self.service.deadline(context.time_remaining())
            future = self.service.submit(request, deadline)
            try:
                response = future.result(timeout=max(deadline - time.monotonic(), 0.0))
            except futures.TimeoutError:
                raise DeadlineExceededError("the request's deadline passed") from None
        except GraspdError as exc:
            self.service.record(interface, request_id, started, error=exc, cell=cell)
            raise
        except Exception as exc:
            log.exception("internal error", extra={"request_id": request_id})
            self.service.record(interface, request_id, started, cell=cell)
            raise GraspdError("internal error (logged by the server)") from exc
        self.service.record(interface, request_id, started, response=response, cell=cell)
        return response

    def Detect(self, request, context):  # noqa: N802 (the proto's method name)
        try:
            return to_proto(self._run(request, context, "grpc"), graspd_pb2.DetectResponse)
        except GraspdError as exc:
            abort(context, exc.kind, str(exc))

    def DetectStream(  # noqa: N802 (the proto's method name)
        self, request_iterator, context
    ) -> Iterator[graspd_pb2.StreamResult]:
        for message in request_iterator:
            try:
                response = self._run(message, context, "grpc_stream")
            except GraspdError as exc:
                yield graspd_pb2.StreamResult(
                    request_id=message.request_id,
                    error=graspd_pb2.Error(kind=exc.kind.value, message=str(exc)),
                )
                continue
            yield graspd_pb2.StreamResult(
                request_id=response.request_id,
                result=to_proto(response, graspd_pb2.DetectResponse),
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
    threads = settings.workers + settings.queue + 4
    server = grpc.server(
        futures.ThreadPoolExecutor(max_workers=threads, thread_name_prefix="grpc"),
        interceptors=[_ApiKey(service)],
        maximum_concurrent_rpcs=threads,  # beyond it: RESOURCE_EXHAUSTED, not an endless wait
        options=[
            ("grpc.max_receive_message_length", limit),
            ("grpc.max_send_message_length", limit),
        ],
    )
    graspd_pb2_grpc.add_GraspdServicer_to_server(_Servicer(service), server)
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
