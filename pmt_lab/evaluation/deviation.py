"""
deviation.py
------------
Per-vertex deviation of a registered scan from its target, and its summary statistics.

Deviation is the distance from a scan vertex to the closest point of the target surface
(exact point-to-triangle), unsigned, and signed by the side of the closest face's normal
(positive on the side the target's normals point to). Percentages are of the target's
axis-aligned bounding-box diagonal, as in the paper. Nothing here registers or draws.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmt_lab.evaluation.closest import ClosestPoints, TriangleIndex


@dataclass(frozen=True)
class DeviationStats:
    """Summary of a deviation field (mm, and % of the target diagonal).

    Attributes
    ----------
    n : int
      Scan vertices.
    diagonal_mm : float
      Target bounding-box diagonal the percentages refer to, mm.
    mean_mm, median_mm, rms_mm, p95_mm, max_mm : float
      Of the unsigned deviation, mm.
    mean_pct, median_pct, rms_pct, p95_pct, max_pct : float
      The same in %.
    signed_mean_mm, signed_min_mm, signed_max_mm : float
      Of the signed deviation, mm.
    """

    n: int
    diagonal_mm: float
    mean_mm: float
    median_mm: float
    rms_mm: float
    p95_mm: float
    max_mm: float
    mean_pct: float
    median_pct: float
    rms_pct: float
    p95_pct: float
    max_pct: float
    signed_mean_mm: float
    signed_min_mm: float
    signed_max_mm: float

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return asdict(self)


def deviation_stats(deviation: ArrayLike, signed: ArrayLike, diagonal: float) -> DeviationStats:
    """Mean, median, RMS, 95th percentile and maximum of a deviation field.

    Parameters
    ----------
    deviation : (n,) float
      Unsigned deviation per scan vertex, mm.
    signed : (n,) float
      Signed deviation per scan vertex, mm.
    diagonal : float
      Target bounding-box diagonal, mm.

    Returns
    -------
    stats : DeviationStats
    """
    d = np.asanyarray(deviation, dtype=np.float64)
    s = np.asanyarray(signed, dtype=np.float64)
    if len(d) == 0:
        raise ValueError("no deviations to summarise")
    if not diagonal > 0.0:
        raise ValueError(f"diagonal must be positive, got {diagonal}")
    mean = float(d.mean())
    median = float(np.median(d))
    rms = float(np.sqrt(np.mean(d * d)))
    p95 = float(np.percentile(d, 95.0))
    top = float(d.max())
    pct = 100.0 / diagonal
    return DeviationStats(
        n=len(d),
        diagonal_mm=float(diagonal),
        mean_mm=mean,
        median_mm=median,
        rms_mm=rms,
        p95_mm=p95,
        max_mm=top,
        mean_pct=mean * pct,
        median_pct=median * pct,
        rms_pct=rms * pct,
        p95_pct=p95 * pct,
        max_pct=top * pct,
        signed_mean_mm=float(s.mean()),
        signed_min_mm=float(s.min()),
        signed_max_mm=float(s.max()),
    )


def signed_deviation(
    points: ArrayLike, closest: ClosestPoints, index: TriangleIndex
) -> NDArray[np.float64]:
    """Signed distance: unsigned distance with the sign of ``(p - c) · n_face``, mm.

    Parameters
    ----------
    points : (n, 3) float
      Registered scan vertices, mm.
    closest : ClosestPoints
      Their closest points on the target.
    index : TriangleIndex
      The target (for its face normals).

    Returns
    -------
    signed : (n,) float
      Positive where the vertex lies on the side the target's face normal points to.
    """
    p = np.asanyarray(points, dtype=np.float64)
    side = np.einsum("ij,ij->i", p - closest.points, index.normals[closest.face])
    return np.where(side < 0.0, -closest.distance, closest.distance)
