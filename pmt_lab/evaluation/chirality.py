"""
chirality.py
------------
Is the scanned film the target's mirror image?

A film can fold onto the mirror branch of its pattern: every crease folds the other way and
the result is the target reflected, not rotated. Rigid registration (proper rotations only,
`pmt_lab.evaluation.registration`) then finds the best *rotation* of a mirror image, which
for an asymmetric target can still look like a fair score (a mirror-image scan of a lopsided
patch scores about 0.5 % of the diagonal) although a reflection fits it exactly. So the
evaluation also registers the reflected scan and compares.

"Clearly better" (the threshold, both in `pmt_lab.evaluation.tolerances`): the mirror's
mean deviation is at most ``tol.mirror_ratio`` (0.5) times the direct one *and* lower by at
least ``tol.mirror_min_gain_fraction`` (0.2 %) of the target's bounding-box diagonal. The
ratio keeps noise and local shape errors, which shift both fits alike, from flipping the
verdict; the absolute gain keeps two near-perfect fits (a scan of a symmetric target, where
the mirror image *is* the target, both fits at rounding level) from being called anything.
A target with a mirror symmetry (dome, saddle) fits its mirror image as well as itself, so
the ratio stays near 1 and such a target never claims a mirror.

The reported deviation stays the direct fit's: the film is scored as it is; the mirror fit
is a diagnosis. This module never reads files and never changes the meshes it is given.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmt_lab.evaluation.closest import TriangleIndex
from pmt_lab.evaluation.registration import Pose, register
from pmt_lab.evaluation.tolerances import tol

logger = logging.getLogger(__name__)

#: The reflection applied to the scan: x -> -x in the scan's own frame (any reflection
#: will do; the registration supplies the rotation).
REFLECTION: NDArray[np.float64] = np.diag([-1.0, 1.0, 1.0])


@dataclass(frozen=True)
class Chirality:
    """The mirror-image check of one evaluation.

    Attributes
    ----------
    mirrored : bool
      True when the reflected scan fits the target clearly better than the scan (see the
      module docstring for the threshold).
    mirror_mean_deviation_mm : float
      Mean point-to-surface distance of all scan vertices after reflecting the scan and
      registering it, mm.
    direct_mean_deviation_mm : float
      The same for the scan as it is (the evaluation's mean deviation), mm.
    diagonal_mm : float
      Target bounding-box diagonal, mm.
    mirror_pose : Pose
      Registration of the reflected scan: ``x_target = R @ (REFLECTION @ x_scan) + t``.
    seconds : float
      Wall time of the check (in the evaluation's ``timings`` as ``mirror``, not in
      `as_dict`, which stays equal for equal inputs).
    """

    mirrored: bool
    mirror_mean_deviation_mm: float
    direct_mean_deviation_mm: float
    diagonal_mm: float
    mirror_pose: Pose
    seconds: float

    @property
    def ratio(self) -> float:
        """Mirror over direct mean deviation (inf when the direct fit is exact)."""
        if self.direct_mean_deviation_mm <= 0.0:
            return float("inf")
        return self.mirror_mean_deviation_mm / self.direct_mean_deviation_mm

    def warning(self) -> str | None:
        """One line for the operator when the film looks mirrored, else None."""
        if not self.mirrored:
            return None
        return (
            f"MIRRORED? the scan's mirror image fits the target far better "
            f"({self.mirror_mean_deviation_mm:.3f} mm mean deviation against "
            f"{self.direct_mean_deviation_mm:.3f} mm): the film probably folded onto the "
            "mirror branch of its pattern"
        )

    def as_dict(self) -> dict[str, Any]:
        """The contract's ``chirality`` object (``mirrored``, ``mirror_mean_deviation_mm``)
        plus detail keys."""
        return {
            "mirrored": self.mirrored,
            "mirror_mean_deviation_mm": self.mirror_mean_deviation_mm,
            "direct_mean_deviation_mm": self.direct_mean_deviation_mm,
            "ratio": self.ratio if np.isfinite(self.ratio) else None,
            "threshold": {
                "max_ratio": tol.mirror_ratio,
                "min_gain_pct": 100.0 * tol.mirror_min_gain_fraction,
            },
            "mirror_pose": {
                "reflection": REFLECTION.tolist(),
                **self.mirror_pose.as_dict(),
            },
        }


def is_clearly_better(mirror_mm: float, direct_mm: float, diagonal_mm: float) -> bool:
    """The "clearly better" rule: ratio and absolute gain (module docstring)."""
    gain = direct_mm - mirror_mm
    return bool(
        mirror_mm <= tol.mirror_ratio * direct_mm
        and gain >= tol.mirror_min_gain_fraction * diagonal_mm
    )


def check_mirror(
    scan_vertices: ArrayLike,
    scan_faces: ArrayLike,
    index: TriangleIndex,
    target_vertices: ArrayLike,
    target_faces: ArrayLike,
    direct_mean_mm: float,
    diagonal_mm: float,
    seed: int = 0,
) -> Chirality:
    """Register the reflected scan and decide whether the film is mirrored.

    Parameters
    ----------
    scan_vertices : (n, 3) float
      Scan vertices in the scan's own coordinates, mm.
    scan_faces : (f, 3) int
      Scan triangles.
    index : TriangleIndex
      The target's closest-point index (shared with the direct registration).
    target_vertices : (v, 3) float
      Target vertices, mm.
    target_faces : (m, 3) int
      Target triangles.
    direct_mean_mm : float
      Mean deviation of the direct registration, mm.
    diagonal_mm : float
      Target bounding-box diagonal, mm.
    seed : int
      Seed of the registration's subsamples (as the direct one).

    Returns
    -------
    chirality : Chirality
    """
    began = time.perf_counter()
    sv = np.asanyarray(scan_vertices, dtype=np.float64)
    # A reflection turns the faces' winding; reversing it keeps the normals outward.
    faces = np.asanyarray(scan_faces, dtype=np.int64)[:, ::-1]
    reflected = sv @ REFLECTION.T
    reg = register(reflected, faces, target_vertices, target_faces, index=index, seed=seed)
    mirror = reg.mean_distance_mm
    mirrored = is_clearly_better(mirror, direct_mean_mm, diagonal_mm)
    seconds = time.perf_counter() - began
    logger.info(
        "mirror check: reflected scan %.4f mm, scan %.4f mm -> %s (%.2f s)",
        mirror,
        direct_mean_mm,
        "MIRRORED" if mirrored else "not mirrored",
        seconds,
    )
    return Chirality(mirrored, mirror, float(direct_mean_mm), float(diagonal_mm), reg.pose, seconds)
