"""``pmt-lab runs list|show``: protocol runs and their state (``resume`` needs a station)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from sqlalchemy import select

from pmt_lab.commands.common import add_db_option, add_json_option, open_db_from_args
from pmt_lab.db.models import Event, Run, Sample
from pmt_lab.errors import BadInputError
from pmt_lab.protocols.recorder import RunState


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``runs list``, ``runs show`` and ``runs resume``."""
    parser = subparsers.add_parser("runs", help="protocol runs: list, show, resume")
    sub = parser.add_subparsers(dest="runs_command", metavar="ACTION", required=True)
    listing = sub.add_parser("list", help="list runs, newest first")
    listing.add_argument("--unfinished", action="store_true", help="only runs not finished")
    show = sub.add_parser("show", help="a run's steps, state and events")
    show.add_argument("run_id", type=int, metavar="ID")
    resume = sub.add_parser("resume", help="resume an unfinished run where it stopped")
    resume.add_argument("run_id", type=int, metavar="ID")
    for p, handler in ((listing, run_list), (show, run_show), (resume, run_resume)):
        add_db_option(p)
        add_json_option(p)
        p.set_defaults(handler=handler)


def _summary(run: Run, sample: str | None) -> dict[str, Any]:
    return {
        "run_id": run.id,
        "protocol": run.protocol,
        "version": run.protocol_version,
        "sample": sample,
        "status": run.status,
        "current_step": run.current_step,
        "operator": run.operator,
        "station": run.station,
        "started_at": run.started_at.isoformat(),
        "updated_at": run.updated_at.isoformat(),
        "message": (run.state or {}).get("message", ""),
    }


def run_list(args: argparse.Namespace) -> int:
    """List runs."""
    db, _ = open_db_from_args(args)
    with db.read() as session:
        query = select(Run, Sample.label).outerjoin(Sample, Run.sample_id == Sample.id)
        if args.unfinished:
            query = query.where(Run.status.not_in(("completed", "aborted", "scrapped")))
        rows = [
            _summary(run, label)
            for run, label in session.execute(query.order_by(Run.id.desc())).all()
        ]
    db.dispose()
    if args.json:
        print(json.dumps({"runs": rows}))
        return 0
    if not rows:
        print("no runs")
        return 0
    for r in rows:
        step = r["current_step"] or "-"
        print(
            f"{r['run_id']:>5}  {r['protocol']} {r['version']:<3} {r['sample'] or '-':<14} "
            f"{r['status']:<10} {step:<16} {r['updated_at'][:16]}  {r['message']}"
        )
    return 0


def run_show(args: argparse.Namespace) -> int:
    """Show one run."""
    db, _ = open_db_from_args(args)
    with db.read() as session:
        run = session.get(Run, args.run_id)
        if run is None:
            raise BadInputError(f"no run {args.run_id}; see `pmt-lab runs list`")
        sample = session.get(Sample, run.sample_id) if run.sample_id else None
        payload = _summary(run, sample.label if sample else None)
        payload["steps"] = RunState.model_validate(run.state or {}).step_summaries()
        payload["parameters"] = run.parameters
        payload["events"] = [
            {"time": e.time.isoformat(), "step": e.step, "kind": e.kind, "payload": e.payload}
            for e in session.scalars(select(Event).where(Event.run_id == run.id).order_by(Event.id))
        ]
    db.dispose()
    if args.json:
        print(json.dumps(payload))
        return 0
    print(
        f"run {payload['run_id']}  {payload['protocol']} {payload['version']}  sample "
        f"{payload['sample'] or '-'}  {payload['status']}"
    )
    if payload["message"]:
        print(f"  {payload['message']}")
    for s in payload["steps"]:
        secs = "" if s["protocol_seconds"] is None else f"{s['protocol_seconds']:>10.0f} s"
        print(f"  {s['name']:<18} {s['status']:<12} {secs}")
    print(f"  {len(payload['events'])} events")
    return 0


def run_resume(args: argparse.Namespace) -> int:
    """Resume a run; dry runs on a rebuilt simulated bench, bench runs in the TUI."""
    import asyncio

    from pmt_lab.commands.common import load_from_args
    from pmt_lab.commands.dryrun_cmd import ProgressPrinter, report
    from pmt_lab.dryrun import resume_config, run_dry

    db, actor = open_db_from_args(args)
    try:
        with db.read() as session:
            run = session.get(Run, args.run_id)
            if run is None:
                raise BadInputError(f"no run {args.run_id}; see `pmt-lab runs list`")
            status = run.status
        if status in ("completed", "aborted", "scrapped"):
            raise BadInputError(f"run {args.run_id} is {status}; there is nothing to resume")
        config = resume_config(db, args.run_id)
        progress = ProgressPrinter()
        result = asyncio.run(
            run_dry(
                db,
                load_from_args(args).settings,
                actor,
                config=config,
                resume_run=args.run_id,
                listener=progress,
                notes=progress.note,
            )
        )
    finally:
        db.dispose()
    report(result, args.json)
    return 0 if result.status == "completed" else 1
