"""jobs.reason_code: why a job waits or failed when the cause is outside it (its reference)

A measurement session's job records ``reference_failed`` when it failed because its
campaign's reference session did, so that a new or reprocessed reference finds and
restarts exactly those jobs, across restarts of the API and workers; ``no_reference``
while it waits on a campaign that has no reference session yet.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-20 10:12:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column(
                "reason_code",
                sa.String(length=40),
                nullable=True,
                comment="why it waits or failed, when the cause is outside the job: 'no_reference', "
                "'reference_failed'",
            )
        )


def downgrade() -> None:
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_column("reason_code")
