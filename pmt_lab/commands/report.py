"""``pmt-lab report table1|table2``: the paper's tables from this station's data."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from pmt_lab.commands.common import add_db_option, open_db_from_args
from pmt_lab.db.repository import get_batch
from pmt_lab.reports import render
from pmt_lab.reports.deviations import specimen_deviations
from pmt_lab.reports.tables import specimen_values, table1, table2

RENDERERS: dict[str, dict[str, Callable[[Any], str]]] = {
    "table1": {"text": render.table1_text, "csv": render.table1_csv, "json": render.table1_json},
    "table2": {"text": render.table2_text, "csv": render.table2_csv, "json": render.table2_json},
    "deviations": {
        "text": render.deviations_text,
        "csv": render.deviations_csv,
        "json": render.deviations_json,
    },
}


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``report table1``, ``report table2`` and ``report deviations``."""
    parser = subparsers.add_parser(
        "report", help="Table 1, Table 2 and the deviation table from the database"
    )
    sub = parser.add_subparsers(dest="report_command", metavar="REPORT", required=True)
    for name, help_text in (
        ("table1", "dimensions through the steps, mean ± SD per region"),
        ("table2", "swelling, shrinkage and strain differential ratios"),
    ):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--format", choices=render.FORMATS, default="text")
        p.add_argument("--batch", help="only samples of this batch")
        if name == "table1":
            p.add_argument("--quantity", choices=("length", "thickness", "mass"), default="length")
        add_db_option(p)
        p.set_defaults(handler=run_report, report=name)
    dev = sub.add_parser(
        "deviations", help="per-specimen deviation from the target (mm, % of diagonal, shells)"
    )
    dev.add_argument("--format", choices=render.FORMATS, default="text")
    add_db_option(dev)
    dev.set_defaults(handler=run_deviations, report="deviations")


def run_report(args: argparse.Namespace) -> int:
    """Compute and print a report."""
    db, _ = open_db_from_args(args)
    quantity = getattr(args, "quantity", "length")
    with db.read() as session:
        batch_id = get_batch(session, args.batch).id if args.batch else None
        values = specimen_values(session, quantity, batch_id)
    db.dispose()
    table = table1(values, quantity) if args.report == "table1" else table2(values)
    print(RENDERERS[args.report][args.format](table))
    return 0


def run_deviations(args: argparse.Namespace) -> int:
    """Print the deviation table of every evaluated specimen."""
    db, _ = open_db_from_args(args)
    with db.read() as session:
        rows = specimen_deviations(session)
    db.dispose()
    print(RENDERERS["deviations"][args.format](rows))
    return 0
