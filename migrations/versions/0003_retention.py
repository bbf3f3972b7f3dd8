"""sites.retention and scene_versions.pinned (retention policies, scar3d gc)

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 09:45:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("sites", schema=None) as batch_op:
        batch_op.add_column(sa.Column("retention", sa.JSON(), nullable=True))
    with op.batch_alter_table("scene_versions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("pinned", sa.Boolean(), server_default=sa.false(), nullable=False))


def downgrade() -> None:
    with op.batch_alter_table("scene_versions", schema=None) as batch_op:
        batch_op.drop_column("pinned")
    with op.batch_alter_table("sites", schema=None) as batch_op:
        batch_op.drop_column("retention")
