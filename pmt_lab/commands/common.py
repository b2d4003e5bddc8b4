"""Options and helpers shared by several commands."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    # Imported where used: every command module imports this one, and the CLI imports only
    # the module of the command it runs (``pmt-lab status`` must not load SQLAlchemy's ORM).
    from pmt_lab.config import LoadedSettings
    from pmt_lab.db import Database
    from pmt_lab.db.repository import Actor


def add_db_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--db URL`` (overrides ``database.url`` from config and environment)."""
    parser.add_argument("--db", metavar="URL", help="SQLAlchemy database URL (overrides config)")


def add_json_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--json``: stdout holds exactly one JSON object."""
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def load_from_args(args: argparse.Namespace) -> LoadedSettings:
    """Load the station config honouring ``--config`` and ``--db``."""
    from pmt_lab.config import load_settings

    overrides = {"database.url": getattr(args, "db", None)}
    return load_settings(args.config, overrides)


def add_operator_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--operator NAME`` (overrides ``station.operator``)."""
    parser.add_argument("--operator", help="operator recorded with what this writes")


def open_db_from_args(args: argparse.Namespace) -> tuple[Database, Actor]:
    """Open (and migrate) the configured database; return it and who is acting."""
    from pmt_lab.db import open_database
    from pmt_lab.db.repository import Actor

    settings = load_from_args(args).settings
    db = open_database(settings)
    operator = getattr(args, "operator", None) or settings.station.operator
    return db, Actor(operator=operator, station=settings.station.name)


def database_exists(args: argparse.Namespace) -> tuple[bool, str]:
    """Whether the configured database is there to read (a SQLite file is not created),
    and where it is (password redacted)."""
    from pmt_lab.db.database import redacted

    url = load_from_args(args).settings.database_url()
    where = redacted(url)
    if url.get_backend_name() == "sqlite":
        if url.database in (None, "", ":memory:"):
            return False, where
        return Path(url.database).expanduser().exists(), where
    return True, where
