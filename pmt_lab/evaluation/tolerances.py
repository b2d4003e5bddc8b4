"""
tolerances.py
-------------
Every numeric threshold of the shape evaluation, in one place.

Lengths are in mm, angles in radians, fractions are plain ratios (0.05 = 5 %). Code in
``pmt_lab.evaluation`` reads its thresholds from here and never hard-codes its own, so a
reviewer can see at a glance what the evaluation treats as "zero", "converged" or
"implausible".
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    """Thresholds used by the evaluation (mm, radians, ratios)."""

    #: Faces with an area below this (mm²) are degenerate and dropped on import.
    face_area: float = 1e-12
    #: Point-to-point ICP hands over to the Gauss-Newton polish when the mean
    #: point-to-surface distance changes by less than this fraction per iteration ...
    icp_relative: float = 1e-4
    #: ... or after this many iterations.
    icp_max_iterations: int = 60
    #: The polish is converged when a step moves the pose by less than this rotation
    #: (rad) and this translation (mm) — far below a scanner's resolution (tens of µm) ...
    icp_rotation: float = 1e-6
    icp_translation: float = 1e-4
    #: ... or lowers the RMS distance by less than this fraction ...
    refine_relative: float = 1e-9
    #: ... or after this many steps.
    refine_max_iterations: int = 25
    #: Hypotheses whose point-to-point fit is worse than this multiple of the best one
    #: skip the Gauss-Newton polish (they are far off; they are still scored in full).
    polish_contender_ratio: float = 2.0
    #: Scan vertices used by ICP (a fixed-seed random subsample; all if fewer).
    icp_subsample: int = 2000
    #: Vertices used by the refinement of the winning pose, and its step cap (the winner
    #: gets more steps than the four hypotheses: it is the pose that is reported).
    refine_subsample: int = 20000
    final_refine_max_iterations: int = 40
    #: Hypotheses are ranked by their exact mean point-to-surface distance over this many
    #: scan vertices (a fixed-seed subsample; all of them if fewer); only the final pose is
    #: queried on every vertex (see `pmt_lab.evaluation.registration.register`).
    score_subsample: int = 40000
    #: Two hypotheses whose subsample scores differ by less than this fraction of the best
    #: are a tie (a symmetry of the target: equally good poses); the first of them wins.
    hypothesis_tie_fraction: float = 1e-4
    #: A larger difference smaller than this many standard errors of the paired per-vertex
    #: difference is ambiguous on the subsample: those hypotheses are scored on every vertex.
    hypothesis_ambiguity_z: float = 4.0
    #: A scan whose bounding-box diagonal is below this (mm) is almost surely in metres.
    min_scan_diagonal: float = 1.0
    #: Scan / target diagonal ratio outside [1/r, r] is rejected as not this target.
    max_size_ratio: float = 2.5
    #: A registered scan whose mean deviation exceeds this fraction of the target's
    #: diagonal is "a scan of something else" and rejected (unless forced). The paper's
    #: worst films deviate by about 3 %; a dome target against a ball scores about 15 %,
    #: against a saddle of twice its curvature about 9 %, so this catches only gross
    #: mismatches and lets every plausible failed film through.
    max_mean_deviation_fraction: float = 0.10
    #: Rotation (rad) and translation (fraction of diagonal) beyond which the global pose
    #: check is said to disagree with ICP.
    verify_rotation: float = 0.0175  # 1 degree
    verify_translation_fraction: float = 0.005
    #: ... and score difference (fraction of the ICP score) that counts as disagreement.
    verify_score_fraction: float = 0.05
    #: The scan counts as the target's mirror image when its reflection's mean deviation
    #: is at most this fraction of the scan's own ... (`pmt_lab.evaluation.chirality`)
    mirror_ratio: float = 0.5
    #: ... and lower by at least this fraction of the target's diagonal (0.2 %: 0.12 mm on
    #: a 60 mm target, a few times a structured-light scanner's noise).
    mirror_min_gain_fraction: float = 0.002
    #: Colour map range of the deviation maps, fraction of the diagonal: 0 % blue .. 5 % red.
    map_max_fraction: float = 0.05
    #: Width of the edge shells (mm).
    shell_width: float = 2.0


#: The tolerances in force.
tol = Tolerances()
