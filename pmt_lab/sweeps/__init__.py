"""Design studies at scale: parameter sweeps of design + forward model on Dask.

A sweep spec (:mod:`.spec`, TOML) expands to points; each point (:mod:`.point`) is
designed, morphed and evaluated as one Dask task (:mod:`.runner`); finished points are
kept by content key (:mod:`.store`) so sweeps resume and share points; :mod:`.plots`
draws the results. ``pmt-lab sweep`` (:mod:`.command`) is the front end.

Only :mod:`.spec` and :mod:`.point` are free of the ``sweep`` extra (dask, distributed,
pandas, pyarrow); importing this package imports neither.
"""

from __future__ import annotations

import importlib.util

#: Distributions of the ``sweep`` extra, by import name.
EXTRA_MODULES = ("dask", "distributed", "pandas", "pyarrow")


def missing_extra() -> list[str]:
    """The ``sweep`` extra's modules that are not installed (empty: all are)."""
    return [name for name in EXTRA_MODULES if importlib.util.find_spec(name) is None]
