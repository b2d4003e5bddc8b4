"""The install step's kernel warm-up runs every compiled kernel once."""

from __future__ import annotations

from pmt_lab.precompile import warm


def test_warm_compiles_the_morph_and_evaluation_kernels() -> None:
    seconds = warm()
    assert set(seconds) == {"pmt_lab.morph.kernels", "pmt_lab.evaluation"}
    assert all(s >= 0.0 for s in seconds.values())
