"""typed results: campaign_results (the cyclic deltas, stored at fit time); points leave their table

Every result kind is now stored once, at fit time, as its typed object's ``to_dict()``
(docs/results.md): per session in ``fits`` (``flap``, ``points``, ``modes``, ``laws``,
``leadlag``, ``summary``, ``hub_residuals``, and the reference's ``result``), per campaign in
the new ``campaign_results`` (``cyclic``). The ``points`` table (hub-frame x, y, z and the
residual only) gives way to the ``points`` kind, which has every column of points.csv.

Data: a measurement session's former ``result`` (``SessionResult.to_dict()``) held its flap
table, modes, laws and lead-lag in the typed form already; they become the ``flap``,
``modes``, ``laws`` and ``leadlag`` kinds, and the former untyped ``modes``, ``laws``,
``leadlag`` and ``summary`` rows go. A reference's ``result`` stays as it is (its hub frame
becomes ``hub_residuals``). What cannot be rebuilt from what was stored (points, summaries,
a reference's flap table with its standard errors, the cyclic deltas) is answered by the API
as missing, with the advice to reprocess the session. The downgrade removes the typed kinds
(the code before 0005 reads other shapes): reprocess the sessions after it.

Revision ID: 0005
Revises: 0004
Create Date: 2027-01-10 12:00:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_FITS = sa.table(
    "fits",
    sa.column("id", sa.Integer()),
    sa.column("session_id", sa.String()),
    sa.column("kind", sa.String()),
    sa.column("provisional", sa.Boolean()),
    sa.column("data", sa.JSON()),
    sa.column("created_at", sa.DateTime(timezone=True)),
)
_SESSIONS = sa.table("sessions", sa.column("id", sa.String()), sa.column("role", sa.String()))

TYPED_KINDS = ("flap", "points", "modes", "laws", "leadlag", "summary", "hub_residuals")


def _typed_from_result(role: str, result: dict[str, Any]) -> dict[str, Any]:
    """The typed kinds that a former ``result`` holds already."""
    if role == "reference":
        return {"hub_residuals": result["hub"]} if isinstance(result.get("hub"), dict) else {}
    out: dict[str, Any] = {}
    if isinstance(result.get("flap_table"), dict):
        out["flap"] = result["flap_table"]
    if isinstance(result.get("modes"), dict):
        out["modes"] = result["modes"]
    if isinstance(result.get("laws"), list):
        out["laws"] = {"laws": result["laws"]}
    if isinstance(result.get("leadlag"), dict):
        out["leadlag"] = result["leadlag"]
    return out


def upgrade() -> None:
    op.create_table(
        "campaign_results",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("campaign_id", sa.String(length=32), nullable=False),
        sa.Column("kind", sa.String(length=40), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["campaign_id"],
            ["campaigns.id"],
            name=op.f("fk_campaign_results_campaign_id_campaigns"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaign_results")),
        sa.UniqueConstraint("campaign_id", "kind", name="uq_campaign_results_campaign_id_kind"),
    )
    with op.batch_alter_table("campaign_results", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_campaign_results_campaign_id"), ["campaign_id"], unique=False)

    bind = op.get_bind()
    roles = {r.id: r.role for r in bind.execute(sa.select(_SESSIONS.c.id, _SESSIONS.c.role))}
    results = bind.execute(
        sa.select(_FITS.c.session_id, _FITS.c.provisional, _FITS.c.data).where(_FITS.c.kind == "result")
    ).all()
    # The former untyped rows go; the reference's result stays, a measurement session's is spent.
    bind.execute(sa.delete(_FITS).where(_FITS.c.kind.in_(["modes", "laws", "leadlag", "summary"])))
    now = datetime.now(UTC)
    for session_id, provisional, data in results:
        role = roles.get(session_id, "measurement")
        if role != "reference":
            bind.execute(sa.delete(_FITS).where(_FITS.c.session_id == session_id, _FITS.c.kind == "result"))
        typed = _typed_from_result(role, data if isinstance(data, dict) else {})
        if typed:
            bind.execute(
                sa.insert(_FITS),
                [
                    {
                        "session_id": session_id,
                        "kind": kind,
                        "provisional": provisional,
                        "data": value,
                        "created_at": now,
                    }
                    for kind, value in typed.items()
                ],
            )

    with op.batch_alter_table("points", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_points_session_id"))
    op.drop_table("points")


def downgrade() -> None:
    op.create_table(
        "points",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("session_id", sa.String(length=32), nullable=False),
        sa.Column("revolution", sa.Integer(), nullable=False),
        sa.Column("azimuth_index", sa.Integer(), nullable=False),
        sa.Column("marker_id", sa.Integer(), nullable=False),
        sa.Column("x_mm", sa.Float(), nullable=False),
        sa.Column("y_mm", sa.Float(), nullable=False),
        sa.Column("z_mm", sa.Float(), nullable=False),
        sa.Column("residual_px", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(
            ["session_id"], ["sessions.id"], name=op.f("fk_points_session_id_sessions"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_points")),
    )
    with op.batch_alter_table("points", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_points_session_id"), ["session_id"], unique=False)

    op.get_bind().execute(sa.delete(_FITS).where(_FITS.c.kind.in_(TYPED_KINDS)))

    with op.batch_alter_table("campaign_results", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_campaign_results_campaign_id"))
    op.drop_table("campaign_results")
