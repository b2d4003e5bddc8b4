"""``pmt-lab db upgrade|status``: the sample database's schema."""

from __future__ import annotations

import argparse
import json

from pmt_lab.commands.common import add_db_option, add_json_option, load_from_args
from pmt_lab.db import create_db_engine, redacted
from pmt_lab.db.migrate import backup_sqlite, current_revision, head_revision, upgrade


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``db upgrade`` and ``db status``."""
    parser = subparsers.add_parser("db", help="sample database schema")
    sub = parser.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = sub.add_parser("upgrade", help="migrate the schema to the newest (or a given) revision")
    up.add_argument("revision", nargs="?", default="head", help="target revision (default: head)")
    add_db_option(up)
    up.set_defaults(handler=run_upgrade)
    status = sub.add_parser("status", help="show the database's schema revision")
    add_db_option(status)
    add_json_option(status)
    status.set_defaults(handler=run_status)


def run_upgrade(args: argparse.Namespace) -> int:
    """Back up a SQLite file, then migrate."""
    settings = load_from_args(args).settings
    url = settings.database_url()
    engine = create_db_engine(url)
    try:
        before = current_revision(engine)
        backup = backup_sqlite(url, settings.database.backup_keep, f"rev-{before or 'none'}")
        if backup is not None:
            print(f"backup    {backup}")
        upgrade(engine, args.revision)
        after = current_revision(engine)
    finally:
        engine.dispose()
    print(f"database  {redacted(url)}")
    print(f"revision  {before or '(empty)'} -> {after}")
    return 0


def run_status(args: argparse.Namespace) -> int:
    """Print the current and newest schema revision."""
    settings = load_from_args(args).settings
    url = settings.database_url()
    engine = create_db_engine(url)
    try:
        current = current_revision(engine)
    finally:
        engine.dispose()
    head = head_revision()
    if args.json:
        print(
            json.dumps(
                {
                    "database": redacted(url),
                    "revision": current,
                    "head": head,
                    "up_to_date": current == head,
                }
            )
        )
        return 0
    print(f"database  {redacted(url)}")
    print(f"revision  {current or '(empty)'}" + ("" if current == head else f"  (newest: {head})"))
    return 0
