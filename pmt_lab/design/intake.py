"""
intake.py
---------

From what the user names (a built-in or a mesh file) to the target the tessellation is
built on, with a progress line for every stage.

Imported meshes are resampled into the tessellation's own cell layout by default
(:mod:`pmt_lab.design.resample`): their triangles only describe the surface. ``keep_mesh``
uses the file's triangles as the cells (the old behaviour, for meshes made for this
purpose), and ``remesh`` (subdivide to an edge length) implies it. Built-ins are made of
hexagonal rings already; a cell count or size picks the number of rings.

This module reads files and builds targets; it never solves or writes anything.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pmt_lab.design.resample import DEFAULT_CELL_SIZE_MM, cell_size_for, resample_target
from pmt_lab.design.targets import BUILTIN_TARGETS, Target, builtin_target, load_target, remesh
from pmt_lab.design.workload import check_remesh, check_rings
from pmt_lab.errors import BadInputError

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]

#: Diagonal (mm) and rings of the paper-size built-ins: 4 rings at about 60 mm.
PAPER_DIAGONAL_MM = 60.0
PAPER_RINGS = 4


@dataclass(frozen=True)
class TargetRequest:
    """What the user asked for.

    Attributes
    ----------
    source
        ``dome``, ``saddle``, ``gyroid`` or a mesh file path.
    rings, diagonal
        Built-ins: hexagonal rings and bounding-box diagonal (mm); ``None``: defaults.
    cells, cell_size
        Cell count or cell (edge) size in mm; at most one. Imports default to
        :data:`~pmt_lab.design.resample.DEFAULT_CELL_SIZE_MM`.
    keep_mesh
        Imports: design on the file's own triangles (no resampling).
    remesh
        Imports: subdivide the file's triangles to this edge length, mm (implies
        ``keep_mesh``).
    """

    source: str
    rings: int | None = None
    diagonal: float | None = None
    cells: int | None = None
    cell_size: float | None = None
    keep_mesh: bool = False
    remesh: float | None = None

    def __post_init__(self) -> None:
        if self.cells is not None and self.cell_size is not None:
            raise BadInputError("give --cells or --cell-size, not both")
        if self.cell_size is not None and not self.cell_size > 0:
            raise BadInputError(f"--cell-size must be > 0 mm, got {self.cell_size}")
        builtin = self.source in BUILTIN_TARGETS
        sized = self.cells is not None or self.cell_size is not None
        if builtin and self.rings is not None and sized:
            raise BadInputError("give --rings or --cells/--cell-size for a built-in, not both")
        if not builtin and (self.rings is not None or self.diagonal is not None):
            raise BadInputError(
                "--rings and --diagonal shape the built-in targets; for a mesh file use "
                "--cells N or --cell-size MM"
            )
        if (self.keep_mesh or self.remesh is not None) and sized:
            raise BadInputError(
                "--cells/--cell-size resample the mesh; --keep-mesh/--remesh keep its "
                "triangles: give one of them"
            )

    @property
    def builtin(self) -> bool:
        """The source names a built-in target."""
        return self.source in BUILTIN_TARGETS


def rings_for(diagonal: float, cells: int | None, cell_size: float | None) -> int:
    """Hexagonal rings of a built-in for a cell count (6 rings² faces) or a cell size."""
    if cells is not None:
        cell_size_for(1.0, cells)  # range check with the CLI's message
        return max(1, round(float(np.sqrt(cells / 6.0))))
    assert cell_size is not None
    # 4 rings make cells of DEFAULT_CELL_SIZE_MM at the paper's 60 mm
    size = DEFAULT_CELL_SIZE_MM * PAPER_RINGS * diagonal / PAPER_DIAGONAL_MM
    return max(1, round(size / cell_size))


def prepare_target(
    request: TargetRequest, progress: Progress | None = None
) -> tuple[Target, Target | None]:
    """Build or load, validate and (for imports) resample the target.

    Parameters
    ----------
    request
        What the user asked for.
    progress
        Called with one-line progress messages.

    Returns
    -------
    target
        Validated, mm; raises :class:`BadInputError` naming the problem.
    source
        The imported target before resampling (``None`` for built-ins and kept meshes):
        what a coarser-cell remedy resamples again.
    """
    say = progress or (lambda message: None)
    if request.builtin:
        kwargs: dict[str, float] = {}
        if request.diagonal is not None:
            kwargs["diagonal"] = request.diagonal
        if request.rings is not None:
            kwargs["rings"] = request.rings
        elif request.cells is not None or request.cell_size is not None:
            diagonal = request.diagonal or (57.0 if request.source == "saddle" else 60.0)
            kwargs["rings"] = rings_for(diagonal, request.cells, request.cell_size)
        if "rings" in kwargs:
            check_rings(int(kwargs["rings"]))  # before building it: 10⁵ rings ran minutes
        target = builtin_target(request.source, **kwargs)
        if request.remesh is not None:
            check_remesh(target.vertices, target.faces, request.remesh)  # 0.001 mm: 14 GB
            target = remesh(target, request.remesh)
        return target, None
    say(f"reading {request.source}")
    target = load_target(Path(request.source))
    say(
        f"read {len(target.faces)} faces, {len(target.vertices)} vertices, diagonal "
        f"{target.diagonal:.1f} mm: one disk, units mm"
    )
    if request.remesh is not None:
        say(f"subdividing the file's triangles to {request.remesh:g} mm (--remesh)")
        check_remesh(target.vertices, target.faces, request.remesh)
        return remesh(target, request.remesh), None
    if request.keep_mesh:
        say("designing on the file's own triangles (--keep-mesh)")
        return target, None
    return resample_target(target, request.cell_size, request.cells, progress), target


__all__ = ["PAPER_DIAGONAL_MM", "PAPER_RINGS", "TargetRequest", "prepare_target", "rings_for"]
