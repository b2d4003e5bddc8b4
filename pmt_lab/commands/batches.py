"""``pmt-lab batches list|show|create``: batches of parent film."""

from __future__ import annotations

import argparse
import json
from typing import Any

from pmt_lab.commands.common import (
    add_db_option,
    add_json_option,
    add_operator_option,
    open_db_from_args,
)
from pmt_lab.db.repository import create_batch, get_batch, list_batches, list_samples


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``batches`` commands."""
    parser = subparsers.add_parser("batches", help="batches of parent film")
    sub = parser.add_subparsers(dest="batches_command", metavar="ACTION", required=True)
    listing = sub.add_parser("list", help="list batches with their sample counts")
    show = sub.add_parser("show", help="show one batch and its samples")
    show.add_argument("label")
    create = sub.add_parser("create", help="register a batch of parent film")
    create.add_argument("label")
    create.add_argument(
        "--formulation",
        default="EA:tBA 44:56, BDA, TPO 1 wt %",
        help="what the film is made of (default: the paper's)",
    )
    create.add_argument("--notes", default="")
    add_operator_option(create)
    for p, handler in ((listing, run_list), (show, run_show), (create, run_create)):
        add_db_option(p)
        add_json_option(p)
        p.set_defaults(handler=handler)


def run_list(args: argparse.Namespace) -> int:
    """List batches."""
    db, _ = open_db_from_args(args)
    with db.read() as session:
        rows: list[dict[str, Any]] = [
            {
                "label": b.label,
                "formulation": b.formulation,
                "samples": n,
                "created_at": b.created_at.isoformat(),
                "operator": b.operator,
            }
            for b, n in list_batches(session)
        ]
    db.dispose()
    if args.json:
        print(json.dumps({"batches": rows}))
        return 0
    if not rows:
        print("no batches yet; register one with `pmt-lab batches create LABEL`")
        return 0
    width = max(len(r["label"]) for r in rows)
    for r in rows:
        print(
            f"{r['label']:<{width}}  {r['samples']:>4} samples  {r['created_at'][:16]}  "
            f"{r['formulation']}"
        )
    return 0


def run_show(args: argparse.Namespace) -> int:
    """Show a batch."""
    db, _ = open_db_from_args(args)
    with db.read() as session:
        batch = get_batch(session, args.label)
        payload: dict[str, Any] = {
            "label": batch.label,
            "formulation": batch.formulation,
            "notes": batch.notes,
            "created_at": batch.created_at.isoformat(),
            "operator": batch.operator,
            "station": batch.station,
            "samples": [
                {"label": s.label, "status": s.status} for s in list_samples(session, batch)
            ],
        }
    db.dispose()
    if args.json:
        print(json.dumps(payload))
        return 0
    print(f"batch        {payload['label']}")
    print(f"formulation  {payload['formulation']}")
    print(
        f"registered   {payload['created_at'][:19]} by {payload['operator']} "
        f"at {payload['station']}"
    )
    if payload["notes"]:
        print(f"notes        {payload['notes']}")
    samples = payload["samples"]
    print(f"samples      {len(samples)}")
    for s in samples:
        print(f"  {s['label']}  {s['status']}")
    return 0


def run_create(args: argparse.Namespace) -> int:
    """Create a batch."""
    db, actor = open_db_from_args(args)
    with db.write() as session:
        batch = create_batch(session, actor, args.label, args.formulation, args.notes)
        label = batch.label
    db.dispose()
    if args.json:
        print(json.dumps({"label": label}))
    else:
        print(f"registered batch {label}")
    return 0
