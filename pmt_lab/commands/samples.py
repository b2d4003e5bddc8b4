"""``pmt-lab samples list|show|create``: specimens cut from a batch."""

from __future__ import annotations

import argparse
import json
from typing import Any

from pmt_lab.commands.bounds import whole
from pmt_lab.commands.common import (
    add_db_option,
    add_json_option,
    add_operator_option,
    open_db_from_args,
)
from pmt_lab.db.repository import (
    create_samples,
    events_for_sample,
    get_batch,
    get_sample,
    list_samples,
    measurements_for_sample,
)
from pmt_lab.errors import BadInputError


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``samples`` commands."""
    parser = subparsers.add_parser("samples", help="specimens and their history")
    sub = parser.add_subparsers(dest="samples_command", metavar="ACTION", required=True)
    listing = sub.add_parser("list", help="list samples")
    listing.add_argument("--batch", help="only samples of this batch")
    show = sub.add_parser("show", help="show a sample with its measurements and events")
    show.add_argument("label")
    create = sub.add_parser("create", help="register samples cut from a batch")
    create.add_argument("labels", nargs="*", metavar="LABEL", help="sample labels")
    create.add_argument("--batch", required=True, help="the batch they are cut from")
    create.add_argument(
        "--count", type=whole(1, 500), help="create COUNT samples named BATCH-01, -02, …"
    )
    create.add_argument("--notes", default="")
    add_operator_option(create)
    for p, handler in ((listing, run_list), (show, run_show), (create, run_create)):
        add_db_option(p)
        add_json_option(p)
        p.set_defaults(handler=handler)


def run_list(args: argparse.Namespace) -> int:
    """List samples."""
    db, _ = open_db_from_args(args)
    with db.read() as session:
        batch = get_batch(session, args.batch) if args.batch else None
        rows = [
            {
                "label": s.label,
                "batch": s.batch.label,
                "status": s.status,
                "created_at": s.created_at.isoformat(),
            }
            for s in list_samples(session, batch)
        ]
    db.dispose()
    if args.json:
        print(json.dumps({"samples": rows}))
        return 0
    if not rows:
        print("no samples yet; register some with `pmt-lab samples create --batch B LABEL…`")
        return 0
    width = max(len(r["label"]) for r in rows)
    for r in rows:
        print(f"{r['label']:<{width}}  {r['batch']:<12} {r['status']:<11} {r['created_at'][:16]}")
    return 0


def run_show(args: argparse.Namespace) -> int:
    """Show a sample's history."""
    db, _ = open_db_from_args(args)
    with db.read() as session:
        sample = get_sample(session, args.label)
        measurements: list[dict[str, Any]] = [
            {
                "id": m.id,
                "step": m.step,
                "region": m.region,
                "quantity": m.quantity,
                "value": m.value,
                "unit": m.unit,
                "instrument": m.instrument,
                "operator": m.operator,
                "station": m.station,
                "time": m.time.isoformat(),
                "supersedes": m.supersedes_id,
            }
            for m in measurements_for_sample(session, sample)
        ]
        events: list[dict[str, Any]] = [
            {
                "time": e.time.isoformat(),
                "kind": e.kind,
                "step": e.step,
                "operator": e.operator,
                "station": e.station,
                "payload": e.payload,
            }
            for e in events_for_sample(session, sample)
        ]
        payload: dict[str, Any] = {
            "label": sample.label,
            "batch": sample.batch.label,
            "status": sample.status,
            "notes": sample.notes,
            "design_id": sample.design_id,
            "measurements": measurements,
            "events": events,
        }
    db.dispose()
    if args.json:
        print(json.dumps(payload))
        return 0
    print(f"sample  {payload['label']}  (batch {payload['batch']}, {payload['status']})")
    print(f"measurements ({len(measurements)}):")
    for m in measurements:
        region = m["region"] or "-"
        print(
            f"  step {m['step']}  {region:<3}  {m['quantity']:<9} {m['value']:>10.3f} "
            f"{m['unit']:<6} {m['time'][:16]}  {m['operator']}@{m['station']}"
        )
    print(f"events ({len(events)}):")
    for e in events:
        print(f"  {e['time'][:19]}  {e['kind']}")
    return 0


def run_create(args: argparse.Namespace) -> int:
    """Create samples."""
    labels = list(args.labels)
    if args.count is not None:
        if labels:
            raise BadInputError("give either sample labels or --count, not both")
        width = max(2, len(str(args.count)))
        labels = [f"{args.batch}-{i:0{width}d}" for i in range(1, args.count + 1)]
    if not labels:
        raise BadInputError("no sample labels given (or use --count N)")
    db, actor = open_db_from_args(args)
    with db.write() as session:
        batch = get_batch(session, args.batch)
        created = [s.label for s in create_samples(session, actor, batch, labels, args.notes)]
    db.dispose()
    if args.json:
        print(json.dumps({"batch": args.batch, "samples": created}))
    else:
        print(
            f"registered {len(created)} sample(s) in batch {args.batch}: "
            f"{', '.join(created[:5])}{' …' if len(created) > 5 else ''}"
        )
    return 0
