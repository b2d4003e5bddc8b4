"""
point.py
--------

One sweep point, computed where it runs (a Dask worker or the client itself): design
(-> adjoint optimisation) -> forward morph -> evaluation against the target.

:func:`run_point` never raises for a failure of the point's own work: it returns a record
with ``status = "failed"`` and the error, so that a sweep records it and goes on. The
record carries the design's files as bytes (PNG, FOLD, SVG, printer job, design.json, the
morphed STL): the client keeps them in its file store, so workers need no shared storage.

No Dask here: this is plain Python that a worker imports from the installed package.
"""

from __future__ import annotations

import logging
import os
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from pmt_lab.sweeps.spec import Point, target_request

logger = logging.getLogger(__name__)

#: Numbers of the result record (NaN when the point failed before them).
RESULT_FIELDS = (
    "mean_deviation_pct",
    "max_deviation_pct",
    "star_flips",
    "stars",
    "converged",
    "morph_iterations",
    "pattern_ratio",
    "budget_ok",
    "design_seconds",
    "optimize_seconds",
    "morph_seconds",
)


def _design_parameters(point: Point) -> Any:
    from pmt_lab.design.frames import ShrinkRatios
    from pmt_lab.design.pipeline import DesignParameters
    from pmt_lab.design.printer import DEFAULT_PRINTER
    from pmt_lab.morph.material import material_from_record

    d = point.design
    material = material_from_record(point.model, "sweep point model")
    # the model's process ratios are the design's too: a swept membrane ratio changes the
    # budget the design aims at as well as the morph
    ratios = ShrinkRatios(
        membrane=material.membrane_ratio,
        rod=material.rod_ratio,
        swelling=material.swelling,
        source="sweep",
        note="the sweep point's material model",
    )
    return DesignParameters(
        perimeter=d["perimeter"],
        printer=d["printer"] or DEFAULT_PRINTER,
        shrink=d["shrink"],
        apex_offset=d["apex_offset"],
        rod_width=d["rod_width"],
        end_mode=d["end_mode"],
        end_gap=d["end_gap"],
        placement=d["partial_placement"],
        budget_fill=d["budget_fill"],
        truncate=d["truncate"],
        twist_deg=d["twist"],
        full_method=d["full_method"],
        ratios=ratios,
        material=material,
    ), material


def _compute(point: Point, folder: Path, record: dict[str, Any]) -> None:
    from pmt_lab.design.exports import write_all
    from pmt_lab.design.intake import prepare_target
    from pmt_lab.design.pipeline import design
    from pmt_lab.morph import Resolution, morph_design

    resolution: Resolution = (
        point.resolution
        if not isinstance(point.resolution, str)
        else "fine"
        if point.resolution == "fine"
        else "coarse"
    )
    began = time.perf_counter()
    target, _ = prepare_target(target_request(point.target, point.design))
    params, material = _design_parameters(point)
    result = design(target, params)
    record["pattern_ratio"] = float(result.pattern_ratio)
    record["budget_ok"] = bool(result.budget_ok)
    record["design_seconds"] = time.perf_counter() - began
    iterations = int(point.design["optimize"])
    if iterations > 0:
        from pmt_lab.morph.optimize import OptimizeOptions, optimize

        began = time.perf_counter()
        optimised = optimize(result, OptimizeOptions(iterations=iterations, resolution=resolution))
        result = optimised.design
        record["optimize_seconds"] = time.perf_counter() - began
    write_all(result, folder)
    began = time.perf_counter()
    morphed = morph_design(
        folder,
        resolution=resolution,
        source="crease" if point.source == "crease" else "bitmap",
        material=material,
    )
    morphed.report.extra.pop("evaluation", None)
    morphed.write_stl(folder / "morph.stl")
    rep = morphed.report
    record["morph_seconds"] = time.perf_counter() - began
    record["mean_deviation_pct"] = rep.mean_deviation_pct
    record["max_deviation_pct"] = rep.max_deviation_pct
    record["star_flips"] = rep.star_flips
    record["stars"] = rep.stars
    record["converged"] = bool(rep.converged)
    record["morph_iterations"] = rep.iterations
    if not rep.converged:
        raise RuntimeError(
            f"the forward model did not converge ({rep.iterations} iterations, residual "
            f"{rep.residual:.2e} N): no prediction"
        )


def run_point(point: Point) -> dict[str, Any]:
    """Compute one point; failures of its work are returned, not raised.

    Parameters
    ----------
    point
        The point (:func:`pmt_lab.sweeps.spec.expand`).

    Returns
    -------
    record
        ``key``, ``status`` (``ok`` or ``failed``), ``error`` (one line, or None),
        ``traceback``, the numbers of :data:`RESULT_FIELDS` (None where not reached),
        ``seconds`` (wall time, s), ``worker`` (host:pid) and ``files`` (name -> bytes of
        each design file and the morphed STL).
    """
    began = time.perf_counter()
    record: dict[str, Any] = dict.fromkeys(RESULT_FIELDS)
    record.update(key=point.key, status="ok", error=None, traceback=None, files={})
    with tempfile.TemporaryDirectory(prefix="pmt-sweep-") as tmp:
        folder = Path(tmp)
        try:
            _compute(point, folder, record)
        except Exception as exc:  # the point's failure is its result; the sweep goes on
            record["status"] = "failed"
            record["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0][:500]
            record["traceback"] = traceback.format_exc()[-4000:]
            logger.info("sweep point %s failed: %s", point.key[:12], record["error"])
        files: dict[str, bytes] = {}
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                files[path.relative_to(folder).as_posix()] = path.read_bytes()
        record["files"] = files
    record["seconds"] = time.perf_counter() - began
    record["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return record
