"""frames measured by the stream client, and each streamed revolution's live fit

Issue 14, item 5 ("live at the rig's rate"): `flapscope stream` runs stage 1 next to the
cameras and posts each pair's measurements (POST /api/v1/sessions/{id}/measurements), so a
frame may have no images: ``frames.left_key`` and ``right_key`` become nullable, and
``frames.source`` says where stage 1 ran ('images', every row before this revision, or
'points'); ``frames.crops`` lists the small audit crops kept of a measured pair. The table
``live_revolutions`` keeps each revolution's live fit (GET /api/v1/sessions/{id}/live).
The downgrade drops the table and the two columns, and the frames without images with them
(a pair whose images were never sent cannot be kept by the older schema).

Revision ID: 0007
Revises: 0006
Create Date: 2027-03-01 12:00:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("frames", schema=None) as batch_op:
        batch_op.alter_column(
            "left_key",
            existing_type=sa.String(length=500),
            nullable=True,
            comment="null: no image kept (source points)",
        )
        batch_op.alter_column(
            "right_key",
            existing_type=sa.String(length=500),
            nullable=True,
            comment="null: no image kept (source points)",
        )
        batch_op.add_column(
            sa.Column(
                "source",
                sa.String(length=10),
                server_default="images",
                nullable=False,
                comment="images: measured by a worker; points: measured by the stream client",
            )
        )
        batch_op.add_column(
            sa.Column(
                "crops",
                sa.JSON(),
                nullable=True,
                comment="[{side, x, y, width, height, key, sha256}] of the audit crops sent with it",
            )
        )
    op.create_table(
        "live_revolutions",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("session_id", sa.String(length=32), nullable=False),
        sa.Column("revolution", sa.Integer(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False, comment="LiveRevolution.to_dict()"),
        sa.Column(
            "completed_at",
            sa.DateTime(timezone=True),
            nullable=False,
            comment="when its last pair was stored",
        ),
        sa.Column("fitted_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"],
            ["sessions.id"],
            name=op.f("fk_live_revolutions_session_id_sessions"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_live_revolutions")),
        sa.UniqueConstraint("session_id", "revolution", name="uq_live_revolutions_session_id_revolution"),
    )
    with op.batch_alter_table("live_revolutions", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_live_revolutions_session_id"), ["session_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("live_revolutions", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_live_revolutions_session_id"))
    op.drop_table("live_revolutions")
    op.execute("DELETE FROM frames WHERE source = 'points'")
    with op.batch_alter_table("frames", schema=None) as batch_op:
        batch_op.drop_column("crops")
        batch_op.drop_column("source")
        batch_op.alter_column("right_key", existing_type=sa.String(length=500), nullable=False, comment=None)
        batch_op.alter_column("left_key", existing_type=sa.String(length=500), nullable=False, comment=None)
