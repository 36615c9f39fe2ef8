"""calibrations.scene and calibrations.doctor: the rig's scene measured from its first frames

``scene`` is flapscope's scene prior (``flapscope.vision.scene.ScenePrior.to_dict()``):
marker sizes, the depth window of matching and the images' data range, measured once per
calibration from a few reference frames and used for every frame measured with it.
``doctor`` is the check of the campaign made at the same time
(``flapscope.doctor.Diagnosis.to_dict()``), shown on the campaign page.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15 12:00:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("calibrations", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column(
                "scene", sa.JSON(), nullable=True, comment="the scene prior measured from the first frames"
            )
        )
        batch_op.add_column(
            sa.Column("doctor", sa.JSON(), nullable=True, comment="the campaign's check (flapscope doctor)")
        )


def downgrade() -> None:
    with op.batch_alter_table("calibrations", schema=None) as batch_op:
        batch_op.drop_column("doctor")
        batch_op.drop_column("scene")
