"""Inverse design: from a target surface to the exposure bitmap, crease pattern and job.

Pipeline (one module per step): :mod:`targets` (built-in surfaces, mesh import and
validation) → :mod:`tessellation` (star-tuck generalized Resch pattern, star-down) →
:mod:`solver` (sparse constrained Gauss–Newton for developability) → :mod:`unfold`
(flat crease pattern) → :mod:`materials` (mountain/valley, rods, perimeter modes) →
:mod:`frames` (shrink ratios, LCD frame, material budget) → :mod:`raster` (1-bit
bitmap on a printer grid) → :mod:`exports` (PNG, FOLD, SVG, design.json);
:mod:`pipeline` runs them in order.

This package is core code: it never imports a face (TUI, CLI), a driver or a simulator,
and it never prints. Inside the math, lengths are mm and angles radians.
"""
