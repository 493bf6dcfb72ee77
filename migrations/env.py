"""Alembic environment: the URL comes from the caller's config (server.db.migrate) or Settings."""

from alembic import context

from server.db import make_engine
from server.models import Base

config = context.config
url = config.get_main_option("sqlalchemy.url")
if not url:
    from server.settings import get_settings

    url = get_settings().database_url


def run_migrations_online() -> None:
    engine = make_engine(url)
    with engine.connect() as connection:
        context.configure(
            connection=connection,
            target_metadata=Base.metadata,
            render_as_batch=True,  # SQLite alters tables by copying them
        )
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()


if context.is_offline_mode():
    context.configure(url=url, target_metadata=Base.metadata, literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()
else:
    run_migrations_online()
