"""``pmt-lab report table1|table2|deviations|sample``: the paper's tables and figures.

``report sample ID`` writes one sample's Figure-3 page (PNG and PDF) with its deviation
map and shell profile into a folder and prints a text summary (``--json``: one object).
A sample without an evaluated scan is bad input for this report (exit 2): the message
says so and how to add one; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pmt_lab.commands.common import add_db_option, add_json_option, open_db_from_args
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
        "deviations", help="per-specimen deviation from the target (mm, %% of diagonal, shells)"
    )
    dev.add_argument("--format", choices=render.FORMATS, default="text")
    add_db_option(dev)
    dev.set_defaults(handler=run_deviations, report="deviations")
    page = sub.add_parser(
        "sample",
        help="one sample's Figure-3 page: design, scan, deviation map, shells (PNG and PDF)",
    )
    page.add_argument("sample", metavar="ID", help="sample label or id")
    page.add_argument(
        "--out", metavar="DIR", help="folder for the page and maps (default: ./sample-ID-report)"
    )
    page.add_argument(
        "--evaluation", type=int, metavar="N", help="show this evaluation (default: the latest)"
    )
    add_db_option(page)
    add_json_option(page)
    page.set_defaults(handler=run_sample, report="sample")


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


def _safe_name(label: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label)


def run_sample(args: argparse.Namespace) -> int:
    """Write one sample's page and maps; print its summary."""
    from pmt_lab.evaluation.maps import save_figure, write_outputs
    from pmt_lab.reports.sample import no_scan_error, sample_page, sample_record

    db, _ = open_db_from_args(args)
    try:
        with db.read() as session:
            record = sample_record(session, args.sample, args.evaluation)
            if record.evaluation is None:
                raise no_scan_error(record)
            sys.stderr.write(f"pmt-lab: redrawing evaluation {record.evaluation['id']} ...\n")
            figure, result = sample_page(session, db.store, record)
    finally:
        db.dispose()
    name = _safe_name(record.label)
    out = Path(args.out) if args.out else Path.cwd() / f"sample-{name}-report"
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "png": str(save_figure(figure, out / f"sample-{name}.png")),
        "pdf": str(save_figure(figure, out / f"sample-{name}.pdf")),
    }
    for kind, path in write_outputs(result, out, stem=f"sample-{name}").items():
        files[f"evaluation_{kind}"] = path
    payload = record.as_dict()
    payload["files"] = files
    sys.stderr.write(f"pmt-lab: wrote {out}\n")
    if args.json:
        print(json.dumps(payload))
        return 0
    _print_sample(payload)
    return 0


def _print_sample(d: dict[str, Any]) -> None:
    print(f"sample      {d['sample']} (id {d['sample_id']}, batch {d['batch']}, {d['status']})")
    design = d["design"]
    if design is None:
        print("design      none stored")
    else:
        ratios = design["shrink_ratios"] or {}
        print(
            f"design      {design['id']}: {design['target']}, {design['perimeter']} perimeter, "
            f"{design['printer']}; shrink rod {ratios.get('rod', '-')} / membrane "
            f"{ratios.get('membrane', '-')} ({ratios.get('source', '-')})"
        )
    scan, e = d["scan"], d["evaluation"]
    print(
        f"scan        {scan['id']}: {scan['file_name'] or scan['file_sha256'][:12]} "
        f"({scan['vertices']} vertices), {d['scans']} scan(s) stored"
    )
    print(
        f"evaluation  {e['id']} against {e['target']} (diagonal {e['diagonal_mm']:.2f} mm): "
        f"mean {e['mean_deviation_mm']:.3f} mm ({e['mean_deviation_pct']:.2f} %), "
        f"max {e['max_deviation_mm']:.3f} mm ({e['max_deviation_pct']:.2f} %)"
    )
    mirror = e.get("chirality") or {}
    if mirror.get("mirrored"):
        print(
            f"warning     MIRRORED? the scan's mirror image fits the target far better "
            f"({mirror['mirror_mean_deviation_mm']:.3f} mm mean deviation)"
        )
    print("edge shells:")
    for sh in e["shells"]:
        pct = sh.get("mean_deviation_pct")
        print(
            f"  {sh['from_mm']:>5g}-{sh['to_mm']:<5g} mm  n {sh['n']:>7}  "
            f"{'-' if pct is None else f'{pct:.2f} %'}"
        )
    if d["table1"]:
        print("Table 1 (length, mm):")
        for step, regions in d["table1"].items():
            cells = "  ".join(f"{r} {v:.2f}" for r, v in regions.items())
            print(f"  {step:<10} {cells}")
    for kind, path in d["files"].items():
        print(f"{kind:<22}{path}")
