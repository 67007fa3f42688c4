"""The pick records: requests, their kept images, feedback, and the hourly statistics.

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def _scorer() -> list[sa.Column]:
    """The cell and the scorer of one end effector, as statistics and reports are counted by."""
    return [
        sa.Column("cell", sa.String(64), nullable=False),
        sa.Column("end_effector", sa.String(16), nullable=False),
        sa.Column("scorer", sa.String(16), nullable=False),
        sa.Column("model", sa.String(128), nullable=False),
        sa.Column("version", sa.String(16), nullable=False),
    ]


def _key() -> list[sa.Column]:
    """The hourly statistics' key columns."""
    return [sa.Column("hour", sa.Integer, nullable=False), *_scorer()]


def upgrade() -> None:
    op.create_table(
        "requests",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("request_id", sa.String(128), nullable=False),
        sa.Column("cell", sa.String(64), nullable=False),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("interface", sa.String(16), nullable=False),
        sa.Column("latency_ms", sa.Float, nullable=False),
        sa.Column("summary", sa.Text, nullable=False),
        sa.Column("cloud", sa.LargeBinary, nullable=True),
        sa.Column("scene_expires_at", sa.Float, nullable=True),
    )
    op.create_index("ix_requests_request_id", "requests", ["request_id"])
    op.create_index("ix_requests_cell_created_at", "requests", ["cell", "created_at"])
    op.create_table(
        "request_images",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column(
            "request_pk",
            sa.Integer,
            sa.ForeignKey("requests.id", ondelete="CASCADE"),
            nullable=False,
        ),
        sa.Column("name", sa.String(255), nullable=False),
        sa.Column("data", sa.LargeBinary, nullable=False),
    )
    op.create_index("ix_request_images_request_pk", "request_images", ["request_pk"])
    names = ["hour", "cell", "end_effector", "scorer", "model", "version"]
    outcomes = ["picked", "dropped", "missed", "collision", "not_attempted"]
    op.create_table(
        "hourly_stats",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        *_key(),
        sa.Column("requests", sa.Integer, nullable=False),
        *[sa.Column(o, sa.Integer, nullable=False) for o in outcomes],
        sa.UniqueConstraint(*names, name="uq_hourly_stats_key"),
    )
    op.create_index("ix_hourly_stats_cell_hour", "hourly_stats", ["cell", "hour"])
    op.create_table(
        "hourly_latency",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        *_key(),
        sa.Column("bucket", sa.Integer, nullable=False),
        sa.Column("requests", sa.Integer, nullable=False),
        sa.UniqueConstraint(*names, "bucket", name="uq_hourly_latency_key"),
    )
    op.create_index("ix_hourly_latency_hour", "hourly_latency", ["hour"])
    op.create_table(
        "feedback",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column(
            "request_pk",
            sa.Integer,
            sa.ForeignKey("requests.id", ondelete="SET NULL"),
            nullable=True,
        ),
        sa.Column("request_id", sa.String(128), nullable=False),
        sa.Column("rank", sa.Integer, nullable=False),
        sa.Column("outcome", sa.String(16), nullable=False),
        sa.Column("note", sa.String(500), nullable=False),
        sa.Column("created_at", sa.Float, nullable=False),
        *_scorer(),
        sa.UniqueConstraint("request_pk", "rank", name="uq_feedback_request_rank"),
    )
    op.create_index("ix_feedback_cell_created_at", "feedback", ["cell", "created_at"])


def downgrade() -> None:
    op.drop_table("feedback")
    op.drop_table("hourly_latency")
    op.drop_table("hourly_stats")
    op.drop_table("request_images")
    op.drop_table("requests")
