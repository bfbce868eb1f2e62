"""Chunks held until the gap before them fills, the drifters' own quarantine records, rejected
policies in the drifter status, the fleet's signed TUF metadata.

Revision ID: 0002
Revises: 0001
"""
import sqlalchemy as sa
from alembic import op

from hardware.gateway.models import UTCDateTime

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("boots") as b:
        b.add_column(sa.Column("covered", sa.BigInteger(), server_default="-1", nullable=False))
    # boots uploaded before this revision: every chunk stored so far was checked
    op.execute("UPDATE boots SET covered = COALESCE((SELECT MAX(c.last_seq) FROM chunks c "
               "WHERE c.drifter = boots.drifter AND c.boot = boots.boot), -1)")
    with op.batch_alter_table("chunks") as b:
        b.add_column(sa.Column("held", sa.Boolean(), server_default=sa.false(), nullable=False))
        b.add_column(sa.Column("held_body", sa.LargeBinary(), nullable=True))
    with op.batch_alter_table("drifter_status") as b:
        b.add_column(sa.Column("rejected", sa.Text(), nullable=True))
    op.create_table(
        "drifter_quarantine",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("drifter", sa.String(64), nullable=False),
        sa.Column("key", sa.String(64), nullable=False),
        sa.Column("boot", sa.String(32), nullable=True),
        sa.Column("first_seq", sa.BigInteger(), nullable=True),
        sa.Column("last_seq", sa.BigInteger(), nullable=True),
        sa.Column("body_sha256", sa.String(64), nullable=False),
        sa.Column("lines", sa.Integer(), nullable=False),
        sa.Column("record", sa.Text(), nullable=False),
        sa.Column("created", UTCDateTime(), nullable=False),
        sa.UniqueConstraint("drifter", "key", name="uq_drifter_quarantine_key"))
    op.create_index("ix_drifter_quarantine_drifter", "drifter_quarantine", ["drifter"])
    op.create_table(
        "tuf_metadata",
        sa.Column("name", sa.String(64), primary_key=True),
        sa.Column("body", sa.LargeBinary(), nullable=False),
        sa.Column("created", UTCDateTime(), nullable=False))


def downgrade() -> None:
    op.drop_table("tuf_metadata")
    op.drop_index("ix_drifter_quarantine_drifter", "drifter_quarantine")
    op.drop_table("drifter_quarantine")
    with op.batch_alter_table("drifter_status") as b:
        b.drop_column("rejected")
    with op.batch_alter_table("chunks") as b:
        b.drop_column("held_body")
        b.drop_column("held")
    with op.batch_alter_table("boots") as b:
        b.drop_column("covered")
