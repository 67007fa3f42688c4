"""The pick records: requests, their kept images, feedback.

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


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
        sa.Column("cell", sa.String(64), nullable=False),
        sa.Column("end_effector", sa.String(16), nullable=False),
        sa.Column("scorer", sa.String(16), nullable=False),
        sa.Column("model", sa.String(128), nullable=False),
        sa.Column("version", sa.String(16), nullable=False),
        sa.UniqueConstraint("request_pk", "rank", name="uq_feedback_request_rank"),
    )
    op.create_index("ix_feedback_cell_created_at", "feedback", ["cell", "created_at"])


def downgrade() -> None:
    op.drop_table("feedback")
    op.drop_table("request_images")
    op.drop_table("requests")
