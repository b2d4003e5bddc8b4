"""Shape evaluation: a scanned film against its target, as the paper reports it.

Scan -> principal-axis frames with four proper-rotation hypotheses -> rigid ICP ->
exact point-to-surface deviation per scan vertex, in mm and % of the target's
bounding-box diagonal -> 2 mm edge shells -> coloured PLY, PNG maps, shell profile.

The core API is pure: `evaluate` takes meshes (or paths) and returns an
`EvaluationResult`; `write_outputs` writes the files. Nothing here touches the database,
a device or a screen, and nothing here prints.
"""

from pmt_lab.evaluation.closest import TriangleIndex, closest_points
from pmt_lab.evaluation.pipeline import EvaluationResult, evaluate

__all__ = ["EvaluationResult", "TriangleIndex", "closest_points", "evaluate"]
