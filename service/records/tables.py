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
    Column("cell", String(64), nullable=False),
    Column("end_effector", String(16), nullable=False),
    Column("scorer", String(16), nullable=False),
    Column("model", String(128), nullable=False),
    Column("version", String(16), nullable=False),
    UniqueConstraint("request_pk", "rank", name="uq_feedback_request_rank"),
    Index("ix_feedback_cell_created_at", "cell", "created_at"),
)
"""One row per reported grasp; the request's cell and scorer are copied in, so the statistics
outlive the request's own record."""
