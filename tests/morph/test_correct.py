"""The correction loop end to end on a small design: morph, update, re-embed, morph again."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from pmt_lab.design.pipeline import Design, DesignParameters, design
from pmt_lab.design.targets import builtin_target
from pmt_lab.morph.correct import correct


def _lengths(d: Design, edges: np.ndarray) -> np.ndarray:
    flat = d.flat.vertices
    return np.asarray(np.linalg.norm(flat[edges[:, 0]] - flat[edges[:, 1]], axis=1))


def test_one_correction_iteration_reports_both_and_keeps_the_better() -> None:
    start = design(builtin_target("dome", rings=1, diagonal=36.0), DesignParameters())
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


def test_a_forward_model_that_does_not_converge_is_no_candidate_and_ends_the_loop(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from pmt_lab.morph import morph_design as real

    calls: list[int] = []

    def second_not_converged(*args: Any, **kwargs: Any) -> Any:
        result = real(*args, **kwargs)
        calls.append(len(calls))
        if len(calls) == 2:  # the corrected design: "best" by deviation, but no equilibrium
            result.report.converged = False
            result.report.mean_deviation_pct = 0.01
        return result

    monkeypatch.setattr("pmt_lab.morph.correct.morph_design", second_not_converged)
    start = design(builtin_target("dome", rings=1, diagonal=36.0), DesignParameters())
    messages: list[str] = []
    out = correct(start, 3, resolution=2.2, progress=messages.append)
    assert len(calls) == 2  # stopped after the failed one: 3 iterations were asked for
    assert [h["converged"] for h in out.history] == [True, False]
    assert out.best_iteration == 0 and out.design is start
    assert "did not converge" in messages[1] and "loop stops" in messages[1]
