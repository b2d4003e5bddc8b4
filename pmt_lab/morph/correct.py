"""
correct.py
----------

Closed-loop correction of a design with the forward model (after Shimoda et al., who
kept rod lengths and updated membrane lengths until the equilibrium matched the target).

One iteration: morph the current design; for every membrane crease-pattern edge compare
its morphed 3D length ``|Y_e|`` with its designed length ``|Y*_e|`` and ask for the flat
length ``L ← L |Y*_e| / |Y_e|``; re-embed the flat pattern by least squares with the rod
lengths held (weight :data:`ROD_WEIGHT`) and the new membrane lengths soft; re-assign
materials, re-rasterise, write, and morph again. The deviation from the target is
reported per iteration; the design with the lowest mean deviation is returned.
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from pmt_lab.design.pipeline import Design
from pmt_lab.morph import MorphResult, Resolution, morph_design
from pmt_lab.morph.design_io import load_design

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]
#: Weight of the held rod lengths against the soft membrane lengths.
ROD_WEIGHT = 100.0
#: Largest relative change of one membrane length per iteration.
MAX_CHANGE = 0.15


@dataclass
class CorrectionResult:
    """Outcome of the correction loop.

    Attributes
    ----------
    design
        The design with the lowest predicted mean deviation among those whose forward
        model converged (the original if none did).
    history
        Per iteration (0 = the uncorrected design): ``iteration``,
        ``mean_deviation_pct``, ``max_deviation_pct``, ``star_flips``, ``converged``,
        ``seconds``. A forward model that does not converge ends the loop (its shape is
        no prediction, so neither a candidate nor a basis for the next correction).
    best_iteration
        Index into ``history`` of the returned design.
    """

    design: Design
    history: list[dict[str, Any]] = field(default_factory=list)
    best_iteration: int = 0


def _lengths(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.asarray(np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1))


def reembed(flat: np.ndarray, edges: np.ndarray, rest: np.ndarray, rod: np.ndarray) -> np.ndarray:
    """Flat positions whose edge lengths best match ``rest`` (rods held).

    Parameters
    ----------
    flat : (n, 2) float
        Current flat pattern, mm (the start and the gauge: a weak pull keeps the
        pattern's placement).
    edges : (e, 2) int
    rest : (e,) float
        Wanted flat lengths, mm.
    rod : (e,) bool
        Rod edges (weight :data:`ROD_WEIGHT`).

    Returns
    -------
    flat : (n, 2) float
    """
    n = len(flat)
    w = np.where(rod, ROD_WEIGHT, 1.0)
    gauge = 1e-3

    def residual(v: np.ndarray) -> np.ndarray:
        p = v.reshape(n, 2)
        return np.concatenate([w * (_lengths(p, edges) - rest), gauge * (v - flat.reshape(-1))])

    rows = np.repeat(np.arange(len(edges)), 4)
    cols = np.column_stack(
        [2 * edges[:, 0], 2 * edges[:, 0] + 1, 2 * edges[:, 1], 2 * edges[:, 1] + 1]
    ).reshape(-1)
    sparsity = sp.vstack(
        [
            sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(edges), 2 * n)),
            sp.identity(2 * n, format="csr"),
        ]
    )
    fit = least_squares(
        residual, flat.reshape(-1), jac_sparsity=sparsity, method="trf", x_scale="jac"
    )
    return np.asarray(fit.x.reshape(n, 2))


def membrane_update(design_dir: Path, result: MorphResult) -> tuple[np.ndarray, np.ndarray]:
    """Wanted flat lengths after one forward run: ``(rest, rod)`` per FOLD edge."""
    info = load_design(design_dir)
    tree = cKDTree(result.flat)
    _, near = tree.query(info.to_bitmap_frame(info.flat))
    morphed = _lengths(result.vertices[near], info.edges)
    designed = _lengths(info.folded, info.edges)
    flat_len = _lengths(info.flat, info.edges)
    rod = np.array([m == "rod" for m in info.material])
    ratio = np.clip(designed / np.maximum(morphed, 1e-9), 1 - MAX_CHANGE, 1 + MAX_CHANGE)
    rest = np.where(rod, flat_len, flat_len * ratio)
    return rest, rod


def corrected_design(design: Design, flat: np.ndarray) -> Design:
    """The design with a new flat pattern: materials re-assigned, bitmap re-drawn."""
    from pmt_lab.design.materials import assign
    from pmt_lab.design.raster import RasterOptions, rasterise

    params = design.parameters
    new_flat = replace(design.flat, vertices=np.asarray(flat))
    materials = assign(
        design.tessellation,
        design.solution.vertices,
        new_flat.vertices,
        params.ratios,
        params.perimeter,
        params.placement,
    )
    raster = rasterise(
        materials.rods,
        new_flat.vertices,
        params.ratios,
        design.grid,
        RasterOptions(params.rod_width, params.end_mode, params.end_gap),
    )
    return replace(design, flat=new_flat, materials=materials, raster=raster)


def correct(
    design: Design,
    iterations: int,
    *,
    resolution: Resolution = "coarse",
    progress: Progress | None = None,
) -> CorrectionResult:
    """Run the correction loop ``iterations`` times.

    Parameters
    ----------
    design
        A finished design (in memory).
    iterations
        Correction iterations (0 only evaluates the design).
    resolution
        Forward-model resolution.
    progress
        Called with one-line messages.

    Returns
    -------
    result
        Best design and the per-iteration deviations.
    """
    from pmt_lab.design.exports import write_all

    say = progress or (lambda message: None)
    out = CorrectionResult(design)
    best_mean = np.inf
    current = design
    with tempfile.TemporaryDirectory() as tmp:
        for it in range(iterations + 1):
            folder = Path(tmp) / f"iteration-{it}"
            write_all(current, folder)
            result = morph_design(folder, resolution=resolution)
            rep = result.report
            mean = rep.mean_deviation_pct if rep.mean_deviation_pct is not None else np.nan
            mx = rep.max_deviation_pct if rep.max_deviation_pct is not None else np.nan
            out.history.append(
                {
                    "iteration": it,
                    "mean_deviation_pct": mean,
                    "max_deviation_pct": mx,
                    "star_flips": rep.star_flips,
                    "converged": rep.converged,
                    "seconds": rep.seconds,
                }
            )
            if not rep.converged:
                # no equilibrium, no prediction: neither a candidate nor a basis to correct from
                say(
                    f"correction {it}: the forward model did not converge (mean {mean:.2f} % "
                    "not used); the loop stops here"
                )
                logger.warning("correction %d: forward model not converged, loop stopped", it)
                break
            say(f"correction {it}: mean {mean:.2f} %, max {mx:.2f} %, {rep.star_flips} flips")
            if mean < best_mean:
                best_mean, out.design, out.best_iteration = mean, current, it
            if it == iterations:
                break
            rest, rod = membrane_update(folder, result)
            edges = current.tessellation.topo.edges
            info = load_design(folder)
            # FOLD edges are the tessellation's edges in the same order
            assert np.array_equal(info.edges, edges)
            flat = reembed(current.flat.vertices, edges, rest, rod)
            current = corrected_design(current, flat)
    return out
