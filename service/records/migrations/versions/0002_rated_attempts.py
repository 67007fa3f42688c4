"""Attempts at grasps that carried a pick rate (the scorer's pick calibration), counted in the
hourly statistics to read the calibration against the cell's picks.

Revision ID: 0002
Revises: 0001
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

COLUMNS = (
    ("rated_attempts", sa.Integer),
    ("rated_picked", sa.Integer),
    ("expected_picks", sa.Float),
)


def upgrade() -> None:
    with op.batch_alter_table("hourly_stats") as table:
        for name, kind in COLUMNS:
            table.add_column(sa.Column(name, kind, nullable=False, server_default="0"))


def downgrade() -> None:
    with op.batch_alter_table("hourly_stats") as table:
        for name, _ in reversed(COLUMNS):
            table.drop_column(name)
