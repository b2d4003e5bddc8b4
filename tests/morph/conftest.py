"""The morph tests that solve a film run once per linear-solver backend.

CHOLMOD (cvxopt, the optional ``fast`` extra) and SuperLU reach the same equilibria to
rounding, and rounding is exactly what once decided whether a solve "converged": a test
that passes on one backend only is a bug in the solver, not in the machine.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from pmt_lab.morph import linear

BACKENDS = [
    "superlu",
    pytest.param(
        "cholmod",
        marks=pytest.mark.skipif(
            not linear.backend_available("cholmod"), reason="cvxopt not installed"
        ),
    ),
]


@pytest.fixture(scope="module", params=BACKENDS)
def linear_solver(request: pytest.FixtureRequest) -> Iterator[str]:
    """The backend ``auto`` means for these tests (``superlu`` or ``cholmod``); module
    scope, so that a module's solved fixtures are solved on it too."""
    backend = str(request.param)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(linear, "AUTO_BACKEND", backend)
        yield backend
