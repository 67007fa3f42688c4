"""Prometheus metrics of one server: requests by interface and outcome, latency per request
and per pipeline stage, errors by kind, pick feedback, pick records not written."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

from service.api.schemas import FeedbackResponse

BUCKETS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.5, 5.0, 10.0)


class Metrics:
    """One registry per server, so several servers in one process keep their own counts."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "graspd_requests",
            "Detection requests by interface (http, grpc, grpc_stream) and outcome (ok or the "
            "error kind)",
            ["interface", "outcome"],
            registry=self.registry,
        )
        self.errors = Counter("graspd_errors", "Errors by kind", ["kind"], registry=self.registry)
        self.latency = Histogram(
            "graspd_request_seconds",
            "End-to-end detection latency by interface",
            ["interface"],
            buckets=BUCKETS_S,
            registry=self.registry,
        )
        self.stages = Histogram(
            "graspd_stage_seconds",
            "Time per pipeline stage (decode, points, localize, ..., suction, gripper)",
            ["stage"],
            buckets=BUCKETS_S,
            registry=self.registry,
        )
        self.picks = Counter(
            "graspd_picks",
            "Pick feedback by cell, outcome and scorer (model name, or baseline / random)",
            ["cell", "outcome", "scorer"],
            registry=self.registry,
        )
        self.records_dropped = Counter(
            "graspd_records_dropped",
            "Answered requests whose pick record was not written, by reason (queue_full, "
            "database, error)",
            ["reason"],
            registry=self.registry,
        )
        self.in_flight = Gauge(
            "graspd_in_flight", "Requests running or queued", registry=self.registry
        )

    def ok(self, interface: str, seconds: float, timings_ms: dict[str, float]) -> None:
        self.requests.labels(interface, "ok").inc()
        self.latency.labels(interface).observe(seconds)
        for stage, ms in timings_ms.items():
            if stage != "total":
                self.stages.labels(stage).observe(ms / 1000.0)

    def error(self, interface: str, kind: str) -> None:
        self.requests.labels(interface, kind).inc()
        self.errors.labels(kind).inc()

    def pick(self, stored: FeedbackResponse) -> None:
        scorer = stored.scorer.model or stored.scorer.scorer
        self.picks.labels(stored.cell, stored.outcome, scorer).inc()

    def record_dropped(self, reason: str) -> None:
        self.records_dropped.labels(reason).inc()

    def exposition(self) -> bytes:
        """The text exposition format."""
        return generate_latest(self.registry)
