"""`graspd serve`: HTTP (uvicorn) and gRPC in one process over one GraspService; start-up
(models, warm-up on the bundled sample) and graceful stop."""

from __future__ import annotations

import gc
import ipaddress
import logging
import threading
import time

import uvicorn

from service.serve.allocator import reuse_freed_memory
from service.serve.grasp_service import GraspService
from service.serve.grpc_server import create_grpc_server, mark_serving
from service.serve.http_server import create_app
from service.serve.settings import ServerSettings

log = logging.getLogger("graspd.server")


class Servers:
    """HTTP and gRPC over one GraspService, started and stopped together."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self.service = GraspService(settings)
        self.grpc, self.grpc_port = create_grpc_server(self.service)
        self.app = create_app(self.service)
        self.http = uvicorn.Server(
            uvicorn.Config(
                self.app,
                host=settings.host,
                port=settings.http_port,
                log_config=None,
                timeout_graceful_shutdown=settings.grace_s,
                access_log=False,
            )
        )
        self._http_thread = threading.Thread(target=self.http.run, name="http", daemon=True)

    @property
    def http_port(self) -> int:
        """The HTTP port bound (the asked one, or the free one found for 0)."""
        return self.http.servers[0].sockets[0].getsockname()[1]

    def start(self) -> None:
        """Bind both, warm up, become ready; returns once both accept requests.

        What start-up made (modules, models, the warm-up's objects) lives as long as the
        server, so it is frozen out of Python's cyclic collector (gc.freeze; `stop` thaws it,
        for every server of the process, as a test process starts several):
        a full collection then scans only what requests made. Scanning it all took 114-116 ms
        for the 186 000-196 000 objects of a started server (benchmarks/gil_stalls.py), the GIL
        held: every thread stalled, the event loop that answers at a deadline too. Freed
        memory is kept for the next request (`reuse_freed_memory`) from here on."""
        reuse_freed_memory()
        self.grpc.start()
        self._http_thread.start()
        while not self.http.started:
            if not self._http_thread.is_alive():
                raise RuntimeError(
                    f"the HTTP server did not start on port {self.settings.http_port}"
                )
            time.sleep(0.02)
        self.service.warm_up()
        gc.collect()
        gc.freeze()
        mark_serving(self.grpc)
        if self.settings.api_key is None and not _loopback(self.settings.host):
            log.warning(
                "no API key: anyone who reaches this machine may ask for grasps",
                extra={"host": self.settings.host, "hint": "--api-key or GRASPD_API_KEY"},
            )
        log.info(
            "serving",
            extra={
                "http": f"http://{self.settings.host}:{self.http_port}",
                "grpc": f"{self.settings.host}:{self.grpc_port}",
                "scorers": {k: v.scorer for k, v in self.service.detector.scorers().items()},
            },
        )

    def stop(self) -> None:
        """Stop accepting, let in-flight requests finish (up to grace_s), then exit."""
        log.info("shutting down", extra={"grace_s": self.settings.grace_s})
        self.service.ready.clear()
        mark_serving(self.grpc, False)
        grpc_done = self.grpc.stop(self.settings.grace_s)
        self.http.should_exit = True
        self._http_thread.join(self.settings.grace_s + 5)
        grpc_done.wait(self.settings.grace_s + 5)
        self.service.queue.shutdown()
        self.service.records.close()
        gc.unfreeze()
        log.info("stopped")


def _loopback(host: str) -> bool:
    """True for an address only this machine reaches (no key needed there)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
