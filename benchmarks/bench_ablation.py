"""The paper's perimeter ablation as a prediction (``benchmarks/run.py ablation``).

Dome, saddle and gyroid at paper size (4 rings, about 60 mm) are designed with perimeter
none, partial and full as the pipeline does by default, each exposure bitmap is morphed
by the forward model, and the predicted mean deviation (% of the target's bounding-box
diagonal) is printed with the pattern size, how the full perimeter was made and the
ordering. The paper reports none > partial > full for the gyroid (the full perimeter
best, its pattern the smallest). Nothing here is tuned to the paper's percentages: the
designs and the forward model run with their defaults.

Environment: ``PMT_BENCH_ABLATION_RESOLUTION`` (forward-model mesh, default ``coarse``:
membrane 1.6 mm, rod 1.0 mm; ``1.2`` is the converged mesh of docs/morph.md and takes
about twice as long), ``PMT_BENCH_ABLATION_TARGETS`` (comma list), and
``PMT_BENCH_ABLATION_RINGS`` (default 4).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path
from typing import cast

from pmt_lab.design.exports import write_all
from pmt_lab.design.materials import PERIMETER_MODES
from pmt_lab.design.pipeline import DesignParameters, design
from pmt_lab.design.targets import builtin_target
from pmt_lab.errors import PmtLabError
from pmt_lab.morph import Resolution, morph_design

Row = tuple[str, float, str]


def _resolution(text: str) -> Resolution:
    try:
        return float(text)
    except ValueError:
        return cast(Resolution, text)


def main() -> list[Row]:
    """Design and morph every target × perimeter; rows per cell and the orderings."""
    resolution = _resolution(os.environ.get("PMT_BENCH_ABLATION_RESOLUTION", "coarse"))
    targets = os.environ.get("PMT_BENCH_ABLATION_TARGETS", "gyroid,dome,saddle").split(",")
    rings = int(os.environ.get("PMT_BENCH_ABLATION_RINGS", "4"))
    rows: list[Row] = [("load average (1 min) at start", os.getloadavg()[0], "")]
    with tempfile.TemporaryDirectory() as tmp:
        for name in targets:
            means: dict[str, float] = {}
            for perimeter in PERIMETER_MODES:
                tag = f"{name} ({perimeter})"
                start = time.perf_counter()
                try:
                    result = design(
                        builtin_target(name, rings=rings),
                        DesignParameters(perimeter=perimeter),
                    )
                except PmtLabError as exc:
                    print(f"{tag}: design failed: {exc}", file=sys.stderr)
                    continue
                folder = Path(tmp) / f"{name}-{perimeter}"
                write_all(result, folder)
                report = morph_design(folder, resolution=resolution).report
                seconds = time.perf_counter() - start
                mean = report.mean_deviation_pct if report.mean_deviation_pct is not None else -1.0
                mx = report.max_deviation_pct if report.max_deviation_pct is not None else -1.0
                w, h = result.lcd_size
                means[perimeter] = mean if report.converged else float("nan")
                rows += [
                    (f"{tag} pattern width", w, "mm"),
                    (f"{tag} pattern height", h, "mm"),
                    (f"{tag} pattern/target diagonal ratio", result.pattern_ratio, ""),
                    (f"{tag} polygon spread", result.spread_ratio, ""),
                    (f"{tag} predicted mean deviation", mean, "%"),
                    (f"{tag} predicted max deviation", mx, "%"),
                    (f"{tag} star flips (of {report.stars})", report.star_flips, ""),
                    (f"{tag} morph converged", float(report.converged), ""),
                    (f"{tag} time (design + morph)", seconds, "s"),
                ]
                print(
                    f"{tag}: {w:.1f} × {h:.1f} mm (ratio {result.pattern_ratio:.2f}, spread "
                    f"{result.spread_ratio:.2f}, perimeter by {result.perimeter_method}), "
                    f"predicted mean {mean:.2f} % / max {mx:.2f} %, flips {report.star_flips}/"
                    f"{report.stars}, {'converged' if report.converged else 'NOT converged'}, "
                    f"{seconds:.0f} s",
                    file=sys.stderr,
                )
            if len(means) == 3:
                ordered = means["none"] > means["partial"] > means["full"]
                rows.append((f"{name} ordering none > partial > full holds", float(ordered), ""))
                print(
                    f"{name}: none {means['none']:.2f} %, partial {means['partial']:.2f} %, "
                    f"full {means['full']:.2f} % -> none > partial > full "
                    f"{'holds' if ordered else 'does NOT hold'}",
                    file=sys.stderr,
                )
    return rows
