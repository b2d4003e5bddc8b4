"""The results table, the point cache and the plots, without computing points."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

pytest.importorskip("pandas")
pytest.importorskip("pyarrow")

from pmt_lab.db.store import FileStore  # noqa: E402
from pmt_lab.sweeps.plots import write_plots  # noqa: E402
from pmt_lab.sweeps.runner import results_table, swept_columns  # noqa: E402
from pmt_lab.sweeps.spec import Point, expand, parse_spec  # noqa: E402
from pmt_lab.sweeps.store import PointCache, make_row  # noqa: E402


def _points(tmp_path: Path) -> list[Point]:
    spec = parse_spec(
        {
            "target": "dome",
            "design": {"rings": 1, "shrink": [0.4, 0.45, 0.7], "end_mode": ["joined", "gapped"]},
        }
    )
    return expand(spec, tmp_path)


def _record(point: Point, mean: float | None) -> dict[str, object]:
    failed = mean is None
    return {
        "key": point.key,
        "status": "failed" if failed else "ok",
        "error": "BadInputError: shrink must be in (0, 0.5), got 0.7" if failed else None,
        "mean_deviation_pct": mean,
        "max_deviation_pct": None if failed else 3 * mean,  # type: ignore[operator]
        "star_flips": None if failed else 0,
        "seconds": 1.5,
        "worker": "host:1",
        "files": {} if failed else {"design.png": b"png bytes", "design.json": b"{}"},
    }


def test_cache_round_trip_table_order_and_plots(tmp_path: Path) -> None:
    points = _points(tmp_path)
    cache = PointCache(tmp_path / "cache", FileStore(tmp_path / "files"))
    means = {0: 4.0, 1: 3.5, 2: 2.0, 3: 2.5}  # the 0.7 points (4, 5) fail
    rows = []
    for i, point in enumerate(points):
        assert not cache.has(point.key)
        rows.append(cache.put(point, _record(point, means.get(i))))
        assert cache.has(point.key)
    again = [cache.read(p.key) for p in points]
    assert [r["key"] for r in again] == [p.key for p in points]
    assert again[0]["mean_deviation_pct"] == 4.0 and math.isnan(again[4]["mean_deviation_pct"])
    hashes = json.loads(again[0]["files"])
    assert (tmp_path / "files").joinpath(hashes["design.png"][:2], hashes["design.png"]).is_file()
    # nothing half-written is left next to the points
    assert not list((tmp_path / "cache").rglob(".incoming-*"))

    table = results_table(again, points)
    assert list(table["mean_deviation_pct"][:4]) == [2.0, 2.5, 3.5, 4.0]
    assert list(table["status"]) == ["ok"] * 4 + ["failed"] * 2
    assert list(table.columns[:4]) == ["key", "status", "design.shrink", "design.end_mode"]
    assert swept_columns(points) == ["design.shrink", "design.end_mode"]

    plots = write_plots(table, swept_columns(points), tmp_path / "out")
    assert set(plots) == {"vs_shrink", "vs_end_mode", "shrink__end_mode"}
    for path in plots.values():
        assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_lost_point_row_has_its_error(tmp_path: Path) -> None:
    point = _points(tmp_path)[0]
    row = make_row(point, {"status": "failed", "error": "KilledWorker: gone", "files": {}}, {})
    assert row["status"] == "failed" and row["error"] == "KilledWorker: gone"
    assert math.isnan(row["mean_deviation_pct"]) and row["files"] == "{}"
