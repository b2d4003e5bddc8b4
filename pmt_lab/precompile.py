"""Compile the numba kernels into numba's on-disk cache before first use.

``python -m pmt_lab.precompile`` (the Makefile's install step runs it) calls every
compiled kernel once on a tiny input of the types the program passes, so that numba
compiles and caches each of them: the forward model's angle kernels
(:mod:`pmt_lab.morph.kernels`) and the evaluation's z-buffer and corner merge
(:mod:`pmt_lab.evaluation.zbuffer`, :mod:`pmt_lab.evaluation.corners`). Without it the
first dry run or evaluation after an install spends several seconds compiling them.

numba keeps the cache beside each module (``__pycache__``) when that folder is writable,
else in the user's cache folder (``~/.cache/numba``), or wherever ``NUMBA_CACHE_DIR``
says; a cached kernel is recompiled when its source file changes. Nothing here computes
anything the program uses.
"""

from __future__ import annotations

import logging
import sys
import time

import numpy as np

logger = logging.getLogger(__name__)


def warm() -> dict[str, float]:
    """Compile (or load from the cache) every kernel; return seconds per module."""
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    from pmt_lab.morph import kernels

    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.2]])
    hinge = np.array([[0, 1, 2, 3]], dtype=np.int64)
    face = np.array([[0, 1, 2]], dtype=np.int64)
    for mode in (kernels.ENERGY, kernels.HESSIAN):
        kernels.hinge_angles(x, hinge, mode)
        kernels.bend(x, hinge, np.ones(1), mode)
        kernels.corner_angles(x, face, mode)
        kernels.gauss(x, face, np.ones((1, 3)), mode)
    seconds["pmt_lab.morph.kernels"] = time.perf_counter() - start

    start = time.perf_counter()
    from pmt_lab.evaluation.corners import merge_vertices
    from pmt_lab.evaluation.zbuffer import rasterise

    merge_vertices(np.vstack([x, x]), np.array([[0, 1, 2], [4, 5, 7]], dtype=np.int64))
    rasterise(x, np.zeros(len(x)), np.array([[0, 1, 2], [1, 3, 2]], dtype=np.int64), 4.0, 8)
    seconds["pmt_lab.evaluation"] = time.perf_counter() - start
    return seconds


def main() -> int:
    """Warm the cache and say how long each part took (stderr)."""
    for module, took in warm().items():
        sys.stderr.write(f"compiled kernels of {module} ({took:.1f} s)\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
