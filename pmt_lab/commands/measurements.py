"""``pmt-lab measurements import FILE.csv``: hand-taken readings, all rows or none."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pmt_lab.commands.common import (
    add_db_option,
    add_json_option,
    add_operator_option,
    open_db_from_args,
)
from pmt_lab.db.csv_import import OPTIONAL_COLUMNS, REQUIRED_COLUMNS, import_measurements


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``measurements import``."""
    parser = subparsers.add_parser("measurements", help="import hand-taken measurements")
    sub = parser.add_subparsers(dest="measurements_command", metavar="ACTION", required=True)
    imp = sub.add_parser(
        "import",
        help="import a CSV of measurements",
        description=(
            f"Columns {','.join(REQUIRED_COLUMNS)} and optionally {','.join(OPTIONAL_COLUMNS)}. "
            "step: 1-6 or a name (initial, swollen, before-uv, after-uv, washed, dried); "
            "region: irr|non; quantity: length|mass|thickness. Any bad row: nothing is imported."
        ),
    )
    imp.add_argument("file", type=Path, metavar="FILE.csv")
    imp.add_argument(
        "--create-in",
        metavar="BATCH",
        help="create samples the database does not know yet in this batch",
    )
    add_operator_option(imp)
    add_db_option(imp)
    add_json_option(imp)
    imp.set_defaults(handler=run_import)


def run_import(args: argparse.Namespace) -> int:
    """Import the file."""
    db, actor = open_db_from_args(args)
    try:
        result = import_measurements(db, args.file, actor, args.create_in)
    finally:
        db.dispose()
    if args.json:
        print(
            json.dumps(
                {
                    "rows": result.rows,
                    "samples": result.samples,
                    "created_samples": result.created_samples,
                    "file_sha256": result.file_sha256,
                }
            )
        )
    else:
        created = f", {result.created_samples} new" if result.created_samples else ""
        print(
            f"imported {result.rows} measurement(s) for {result.samples} sample(s){created} "
            f"from {args.file}"
        )
    return 0
