"""Per-drifter reach files (issue 25, 4): a policy set's file may be for one drifter only.

Revision ID: 0003
Revises: 0002
"""
import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # files published before this revision are whole files: NULL, every drifter of their variant
    with op.batch_alter_table("policy_set_files") as b:
        b.add_column(sa.Column("drifter", sa.String(64), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("policy_set_files") as b:
        b.drop_column("drifter")
