"""
tolerances.py
-------------

Every numeric tolerance of the design module, in one place.

Lengths are relative to the mean target edge length unless the name says otherwise;
angles are radians.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    """Tolerances used across :mod:`pmt_lab.design`.

    Attributes
    ----------
    zero
        Floating-point zero for normalised quantities (lengths / mean edge length).
    degenerate_area
        A face whose area is below ``degenerate_area * mean_edge**2`` counts as zero-area
        (STL and PLY store float32, so exact zeros arrive as about 1e-7 of a face).
    merge
        Vertices closer than ``merge * mean_edge`` are the same vertex on import.
    constraint
        Solver convergence: max absolute hard-constraint residual (rad or relative length).
    step
        Solver convergence: max absolute step in mean-edge units.
    developable
        Angle-sum residual (rad) a solved state must reach to count as developable.
    unfold
        Max relative placement disagreement (per mean edge) accepted after unfolding.
    overlap
        Relative area excess of the flat triangles over their union that counts as overlap.
    """

    zero: float = 1e-12
    degenerate_area: float = 1e-6
    merge: float = 1e-8
    constraint: float = 1e-11
    step: float = 1e-7
    developable: float = 1e-9
    unfold: float = 1e-9
    overlap: float = 1e-7


#: The tolerances every module uses.
tol = Tolerances()
