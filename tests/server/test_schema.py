"""The schema the migrations make is the one the models describe, on SQLite and PostgreSQL
(Alembic's autogenerate comparison: tables, columns, types, nullability, server defaults,
indexes, unique and foreign keys)."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import Column, Integer, MetaData

from server import db
from server.models import Base


def _differences(url: str, metadata: MetaData) -> list:
    engine = db.make_engine(url)
    try:
        with engine.connect() as connection:
            context = MigrationContext.configure(
                connection, opts={"compare_type": True, "compare_server_default": True}
            )
            return compare_metadata(context, metadata)
    finally:
        engine.dispose()


def test_the_migrated_schema_is_the_models(db_url):
    db.migrate(db_url)
    differences = _differences(db_url, Base.metadata)
    assert differences == [], "\n".join(map(str, differences))


def test_the_comparison_sees_a_model_the_migrations_lack(db_url):
    db.migrate(db_url)
    drifted = MetaData()
    for table in Base.metadata.sorted_tables:
        table.to_metadata(drifted)
    drifted.tables["turns"].append_column(Column("new_count", Integer, nullable=True))
    drifted.tables["studies"].c.token_key.server_default = None
    # a change to a table's columns comes as a list of changes, an added column alone
    found = sorted(
        (change[0], change[2], change[3])
        for difference in _differences(db_url, drifted)
        for change in (difference if isinstance(difference, list) else [difference])
    )
    assert [(kind, table, getattr(column, "name", column)) for kind, table, column in found] == [
        ("add_column", "turns", "new_count"),
        ("modify_default", "studies", "token_key"),
    ]
