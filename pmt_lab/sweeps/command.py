"""
command.py
----------

The work of ``pmt-lab sweep`` after its arguments are parsed: read the spec, find the
cache and the file store, run, write the table, plots and ``sweep.json``, print the
summary. Imports the ``sweep`` extra; :mod:`pmt_lab.commands.sweep_cmd` checks it first.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pmt_lab.config import Settings
from pmt_lab.db.store import FileStore
from pmt_lab.errors import WorkFailedError
from pmt_lab.sweeps.plots import write_plots
from pmt_lab.sweeps.runner import SweepOutcome, run_sweep
from pmt_lab.sweeps.spec import Point, expand, read_spec
from pmt_lab.sweeps.store import PointCache

logger = logging.getLogger(__name__)

#: Folder beside the file store where each sweep leaves its summary (the TUI's Designs
#: screen lists them, :mod:`pmt_lab.tui.sweeps`).
SWEEPS_DIR = "sweeps"


def _clean(value: Any) -> Any:
    """JSON-ready: NaN -> None, numpy scalars -> Python."""
    if hasattr(value, "item") and not isinstance(value, str | bytes):
        value = value.item()
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def file_store(settings: Settings) -> FileStore:
    """The station's file store (beside its SQLite file, else in the data folder)."""
    from pmt_lab.db.database import store_dir_for

    return FileStore(store_dir_for(settings.database_url(), settings.database.data_dir))


def cache_dir(settings: Settings, given: str | None) -> Path:
    """The point cache: ``--cache``, ``sweep.cache_dir``, else ``sweep-points`` in the
    data folder."""
    if given:
        return Path(given)
    if settings.sweep.cache_dir is not None:
        return Path(settings.sweep.cache_dir).expanduser()
    return settings.database.data_dir / "sweep-points"


def best_point(
    outcome: SweepOutcome, points: list[Point], store: FileStore
) -> dict[str, Any] | None:
    """The point of least predicted mean deviation: parameters, prediction, files."""
    table = outcome.table
    ok = table[table["status"] == "ok"]
    if ok.empty:
        return None
    row = ok.iloc[0]
    point = next(p for p in points if p.key == row["key"])
    hashes: dict[str, str] = json.loads(row["files"])
    return {
        "key": point.key,
        "parameters": {name: _clean(value) for name, value in point.swept.items()},
        "design": point.design,
        "model": point.model,
        "prediction": {
            name: _clean(row[name])
            for name in ("mean_deviation_pct", "max_deviation_pct", "star_flips", "stars")
        },
        "files": {name: str(store.path(digest)) for name, digest in hashes.items()},
    }


def _write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".incoming-", suffix=".json")
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        json.dump(data, handle, indent=2)
    os.replace(tmp, path)


def run_command(
    args: argparse.Namespace, settings: Settings, progress: Callable[[str], None]
) -> tuple[dict[str, Any], list[str]]:
    """Run the sweep of ``args.spec``; return its summary (the ``--json`` object) and the
    lines of the text report."""
    spec, folder = read_spec(args.spec)
    name = spec.name or Path(args.spec).stem
    points = expand(spec, folder)
    out = Path(args.out or spec.out or f"sweep-{name}").resolve()
    store = file_store(settings)
    cache = PointCache(cache_dir(settings, args.cache), store)
    scheduler = args.scheduler or settings.sweep.scheduler
    workers = args.workers or settings.sweep.workers or None
    dashboard = None if args.dashboard == "none" else args.dashboard
    progress(f"{name}: {len(points)} points ({spec.sample}), target {spec.target}")
    progress(f"point cache {cache.root}")
    outcome = run_sweep(
        spec,
        points,
        cache,
        scheduler=scheduler,
        workers=workers,
        dashboard=dashboard,
        serial=args.serial,
        retry_failed=args.retry_failed,
        progress=progress,
    )
    table = outcome.table
    try:
        out.mkdir(parents=True, exist_ok=True)
        results = out / "results.parquet"
        table.to_parquet(results, index=False)
        table.drop(columns=["traceback"]).to_csv(out / "results.csv", index=False)
        plots = write_plots(table, outcome.swept, out)
    except OSError as exc:
        raise WorkFailedError(
            f"the sweep's points are in {cache.root} but writing {out} failed ({exc}); run "
            "again with another --out (nothing is recomputed)"
        ) from exc
    done = int((table["status"] == "ok").sum())
    failed = int((table["status"] != "ok").sum())
    best = best_point(outcome, points, store)
    summary: dict[str, Any] = {
        "name": name,
        "spec": str(Path(args.spec).resolve()),
        "target": spec.target,
        "points": len(points),
        "done": done,
        "failed": failed,
        "computed": outcome.computed,
        "cached": outcome.cached,
        "lost": outcome.lost,
        "swept": outcome.swept,
        "best": best,
        "results": str(results),
        "results_csv": str(out / "results.csv"),
        "plots": plots,
        "out": str(out.resolve()),
        "cache": str(cache.root),
        "dashboard": outcome.dashboard,
        "seconds": outcome.seconds,
    }
    _write_json(out / "sweep.json", summary)
    try:
        _write_json(store.root.parent / SWEEPS_DIR / f"{name}.json", summary)
    except OSError as exc:  # the listing is a convenience; the results are written
        logger.warning("could not list the sweep in the data folder: %s", exc)
    progress(
        f"{done} done, {failed} failed ({outcome.computed} computed, {outcome.cached} from the "
        f"cache) in {outcome.seconds:.1f} s; results {results}"
    )
    return summary, text_report(summary, table)


def text_report(summary: dict[str, Any], table: Any) -> list[str]:
    """The human-readable summary: the ten best points, failures, files."""
    swept: list[str] = summary["swept"]
    columns = ["key", *swept, "mean_deviation_pct", "max_deviation_pct", "status"]
    lines = [
        f"sweep     {summary['name']}: {summary['points']} points, {summary['done']} done, "
        f"{summary['failed']} failed",
        "  ".join(c.split(".", 1)[-1] for c in columns),
    ]
    for _, row in table.head(10).iterrows():
        cells = []
        for column in columns:
            value = row[column]
            if column == "key":
                cells.append(str(value)[:10])
            elif isinstance(value, float):
                cells.append("-" if math.isnan(value) else f"{value:.4g}")
            else:
                cells.append(str(value))
        lines.append("  ".join(cells))
    for _, row in table[table["status"] != "ok"].head(5).iterrows():
        lines.append(f"failed    {str(row['key'])[:10]}: {row['error']}")
    lines.append(f"results   {summary['results']}")
    lines.extend(f"plot      {path}" for path in summary["plots"].values())
    return lines
