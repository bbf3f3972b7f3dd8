"""Alembic migrations (`migrations/` at the project root), applied by `scar3d db upgrade`."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect

from service.db.session import make_engine

MIGRATIONS = Path(__file__).resolve().parents[2] / "migrations"


class MigrationError(RuntimeError):
    """The database schema is not what this version of scar3d expects."""


def alembic_config(url: str) -> Config:
    if not (MIGRATIONS / "env.py").is_file():
        raise MigrationError(
            f"{MIGRATIONS}: the migrations folder is missing (install scar3d from its source tree)"
        )
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def head_revision() -> str:
    head = ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()
    assert head is not None
    return head


def current_revision(url: str) -> str | None:
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    finally:
        engine.dispose()


def is_empty(url: str) -> bool:
    """No tables at all (a new database)."""
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            return not inspect(conn).get_table_names()
    finally:
        engine.dispose()


def upgrade(url: str, revision: str = "head") -> None:
    if url.startswith("sqlite:///"):
        Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    command.upgrade(alembic_config(url), revision)


def check_current(url: str) -> None:
    """Raise MigrationError unless the database is at the head revision."""
    current, head = current_revision(url), head_revision()
    if current != head:
        raise MigrationError(
            f"the database is at revision {current or 'none'} but this scar3d needs {head}; "
            "run `scar3d db upgrade`"
        )
