"""The pick-record tables (SQLAlchemy Core). The schema's history is the Alembic migrations
beside this module (service/records/migrations); a test checks the two agree."""

from __future__ import annotations

from sqlalchemy import (
    Column,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Table,
    Text,
    UniqueConstraint,
)

metadata = MetaData()

requests = Table(
    "requests",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("request_id", String(128), nullable=False),
    Column("cell", String(64), nullable=False),
    Column("created_at", Float, nullable=False, doc="unix seconds"),
    Column("interface", String(16), nullable=False),
    Column("latency_ms", Float, nullable=False, doc="server-side, admission to answer"),
    Column("summary", Text, nullable=False, doc="RequestSummary as JSON"),
    Column("cloud", LargeBinary, nullable=True, doc="the scored points (summary.encode_cloud)"),
    Column("scene_expires_at", Float, nullable=True, doc="cloud and images deleted then (unix s)"),
    Index("ix_requests_request_id", "request_id"),
    Index("ix_requests_cell_created_at", "cell", "created_at"),
)
"""One row per answered detection."""

request_images = Table(
    "request_images",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("request_pk", Integer, ForeignKey("requests.id", ondelete="CASCADE"), nullable=False),
    Column("name", String(255), nullable=False, doc="the file name scene.json gives it"),
    Column("data", LargeBinary, nullable=False, doc="the file's bytes, as uploaded"),
    Index("ix_request_images_request_pk", "request_pk"),
)
"""Uploaded image files of the requests whose recording policy keeps them."""

STATS_KEY = ("cell", "end_effector", "scorer", "model", "version")
"""What the statistics are kept apart by (with the hour)."""
OUTCOME_COLUMNS = ("picked", "dropped", "missed", "collision", "not_attempted")
"""hourly_stats' count of each pick outcome (service.api.schemas.PICK_OUTCOMES)."""
RATED_COLUMNS = (
    ("rated_attempts", Integer, "attempts at grasps that carried a pick rate"),
    ("rated_picked", Integer, "of those, picked"),
    ("expected_picks", Float, "the sum of their pick rates: the picks the calibration expected"),
)
"""hourly_stats' counts of attempts whose grasp had a pick rate, to read it against."""


def _scorer_columns() -> list[Column]:
    """The statistics' key: a cell and the scorer of one end effector."""
    return [
        Column("cell", String(64), nullable=False),
        Column("end_effector", String(16), nullable=False),
        Column("scorer", String(16), nullable=False),
        Column("model", String(128), nullable=False),
        Column("version", String(16), nullable=False),
    ]


def _key_columns() -> list[Column]:
    return [Column("hour", Integer, nullable=False, doc="unix seconds // 3600"), *_scorer_columns()]


hourly_stats = Table(
    "hourly_stats",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    *_key_columns(),
    Column("requests", Integer, nullable=False, doc="answered requests this scorer ran in"),
    *(Column(o, Integer, nullable=False, doc=f"reports: {o}") for o in OUTCOME_COLUMNS),
    *(
        Column(name, kind, nullable=False, server_default="0", doc=doc)
        for name, kind, doc in RATED_COLUMNS
    ),
    UniqueConstraint("hour", *STATS_KEY, name="uq_hourly_stats_key"),
    Index("ix_hourly_stats_cell_hour", "cell", "hour"),
)
"""The statistics, counted as requests and reports are written (one row per hour and key), so
that reading them costs the same whatever the number of requests; they outlive the requests."""

hourly_latency = Table(
    "hourly_latency",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    *_key_columns(),
    Column("bucket", Integer, nullable=False, doc="records.stats.latency_bucket"),
    Column("requests", Integer, nullable=False),
    UniqueConstraint("hour", *STATS_KEY, "bucket", name="uq_hourly_latency_key"),
    Index("ix_hourly_latency_hour", "hour"),
)
"""Requests per latency bucket, per hour and key: the latency percentiles."""

feedback = Table(
    "feedback",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("request_pk", Integer, ForeignKey("requests.id", ondelete="SET NULL"), nullable=True),
    Column("request_id", String(128), nullable=False),
    Column("rank", Integer, nullable=False),
    Column("outcome", String(16), nullable=False),
    Column("note", String(500), nullable=False),
    Column("created_at", Float, nullable=False, doc="unix seconds"),
    *_scorer_columns(),
    UniqueConstraint("request_pk", "rank", name="uq_feedback_request_rank"),
    Index("ix_feedback_cell_created_at", "cell", "created_at"),
)
"""One row per reported grasp, with the request's cell and scorer (its hourly_stats key); it
goes with its request (--retention-days), the statistics stay in hourly_stats."""
