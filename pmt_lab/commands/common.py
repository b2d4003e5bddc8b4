"""Options and helpers shared by several commands."""

from __future__ import annotations

import argparse

from pmt_lab.config import LoadedSettings, load_settings


def add_db_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--db URL`` (overrides ``database.url`` from config and environment)."""
    parser.add_argument("--db", metavar="URL", help="SQLAlchemy database URL (overrides config)")


def add_json_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--json``: stdout holds exactly one JSON object."""
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def load_from_args(args: argparse.Namespace) -> LoadedSettings:
    """Load the station config honouring ``--config`` and ``--db``."""
    overrides = {"database.url": getattr(args, "db", None)}
    return load_settings(args.config, overrides)
