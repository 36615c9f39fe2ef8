"""flap_rows: the flap's standard and expanded uncertainty (flap.csv's two trailing columns)

flap.csv gains ``flap_u_mm`` and ``flap_u95_mm`` at its end (docs/formats.md; issue 12: the
uncertainty budget of every published number), and the platform's flap rows with it. Rows
fitted before this revision have neither (null: an empty cell, "unknown"): the budget needs
what only a fit keeps (each revolution's deviation, the calibration's sensitivities), so
reprocess a session to get them. The downgrade drops the two columns.

Revision ID: 0006
Revises: 0005
Create Date: 2027-02-01 12:00:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("flap_rows", schema=None) as batch_op:
        batch_op.add_column(sa.Column("flap_u_mm", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("flap_u95_mm", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("flap_rows", schema=None) as batch_op:
        batch_op.drop_column("flap_u95_mm")
        batch_op.drop_column("flap_u_mm")
