"""jobs.stage: short codes instead of sentences

A job's stage was stored as the sentence the dashboard showed ("waiting for reference
session"); it is now a stable code (``waiting_reference``) that scripts can match, and the
sentence is its label (``backend/states.py``, ``Stage.label``), served beside it as
``stage_label``. Stages whose sentence was one word already (queued, measuring,
streaming, fitting, done) keep it as their code.

The mapping is written out here, not imported, so that this migration keeps meaning what it
meant when it was written.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-21 09:30:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# sentence stored until 0003 -> code stored from 0004 on
SENTENCE_TO_CODE = {
    "waiting for calibration": "waiting_calibration",
    "solving calibration": "solving",
    "waiting for reference frames": "waiting_reference_frames",
    "waiting for reference session": "waiting_reference",
}
COMMENT = "a stage code (backend/states.py Stage)"

_jobs = sa.table("jobs", sa.column("stage", sa.String(40)))


def _rename(mapping: dict[str, str]) -> None:
    for old, new in mapping.items():
        op.execute(_jobs.update().where(_jobs.c.stage == old).values(stage=new))


def upgrade() -> None:
    _rename(SENTENCE_TO_CODE)
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.alter_column(
            "stage", existing_type=sa.String(length=40), existing_nullable=False, comment=COMMENT
        )


def downgrade() -> None:
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.alter_column(
            "stage",
            existing_type=sa.String(length=40),
            existing_nullable=False,
            comment=None,
            existing_comment=COMMENT,
        )
    _rename({code: sentence for sentence, code in SENTENCE_TO_CODE.items()})
