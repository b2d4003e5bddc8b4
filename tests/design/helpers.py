"""Small targets and solved designs shared by the design tests (cached: they are pure)."""

from __future__ import annotations

from functools import cache

import numpy as np

from pmt_lab.design import tessellation
from pmt_lab.design.pipeline import Design, DesignParameters, design
from pmt_lab.design.solver import SolveResult, solve
from pmt_lab.design.targets import Target, builtin_target
from pmt_lab.design.tessellation import Tessellation, TessellationParameters


@cache
def small_target(name: str = "dome", rings: int = 2) -> Target:
    return builtin_target(name, rings=rings)


@cache
def solved(name: str = "dome", rings: int = 2) -> tuple[Tessellation, SolveResult]:
    tess = tessellation.build(small_target(name, rings), TessellationParameters(0.45, 0.45))
    return tess, solve(tess)


@cache
def small_design(
    name: str = "saddle", perimeter: str = "none", end_mode: str = "joined", rings: int = 2
) -> Design:
    params = DesignParameters(perimeter=perimeter, end_mode=end_mode)  # type: ignore[arg-type]
    return design(small_target(name, rings), params)


def finite_difference(func, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian of ``func`` (vector -> vector) at ``x`` (flattened)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    f0 = np.asarray(func(x))
    jac = np.zeros((len(f0), len(x)))
    for i in range(len(x)):
        step = np.zeros_like(x)
        step[i] = h
        jac[:, i] = (np.asarray(func(x + step)) - np.asarray(func(x - step))) / (2 * h)
    return jac
