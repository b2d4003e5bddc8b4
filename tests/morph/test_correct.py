"""The correction loop end to end on a small design: morph, update, re-embed, morph again."""

from __future__ import annotations

import numpy as np

from pmt_lab.design.pipeline import Design, DesignParameters, design
from pmt_lab.design.targets import builtin_target
from pmt_lab.morph.correct import correct


def _lengths(d: Design, edges: np.ndarray) -> np.ndarray:
    flat = d.flat.vertices
    return np.asarray(np.linalg.norm(flat[edges[:, 0]] - flat[edges[:, 1]], axis=1))


def test_one_correction_iteration_reports_both_and_keeps_the_better() -> None:
    start = design(builtin_target("dome", rings=1, diagonal=30.0), DesignParameters())
    messages: list[str] = []
    out = correct(start, 1, resolution=2.2, progress=messages.append)

    assert [h["iteration"] for h in out.history] == [0, 1]
    means = [h["mean_deviation_pct"] for h in out.history]
    assert all(np.isfinite(means)) and all(h["converged"] for h in out.history)
    assert out.best_iteration == int(np.argmin(means))
    assert len(messages) == 2 and messages[0].startswith("correction 0: mean")
    if out.best_iteration == 0:
        assert out.design is start
    else:
        # the corrected pattern moved its membrane and held its rods
        assert not np.allclose(out.design.flat.vertices, start.flat.vertices)
        edges = start.tessellation.topo.edges
        mountain = edges[np.array(start.materials.assignment) == "M"]  # the rods
        np.testing.assert_allclose(
            _lengths(out.design, mountain), _lengths(start, mountain), rtol=1e-3
        )
