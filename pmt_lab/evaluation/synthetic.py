"""
synthetic.py
------------
Analytic test surfaces with known geometry: flat disk, spherical cap, saddle.

Used by the tests, the benchmark and demonstrations, where the right answer must be
known in closed form. Real targets come from ``pmt_lab.design``; nothing here is a
production target.
"""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import Delaunay


def disk_points(radius: float, spacing: float) -> NDArray[np.float64]:
    """Concentric rings of points filling a disk, ring 0 at the centre.

    Parameters
    ----------
    radius : float
      Disk radius, mm.
    spacing : float
      Approximate point spacing, mm.

    Returns
    -------
    points : (n, 2) float
      Points, mm; the outermost ring lies exactly on the circle.
    """
    rings = max(1, int(np.ceil(radius / spacing)))
    out = [np.zeros((1, 2))]
    for i in range(1, rings + 1):
        r = radius * i / rings
        count = max(6, int(np.round(2.0 * np.pi * r / spacing)))
        a = 2.0 * np.pi * np.arange(count) / count + (i % 2) * np.pi / count
        out.append(np.column_stack([r * np.cos(a), r * np.sin(a)]))
    return np.vstack(out)


def flat_disk(radius: float = 25.0, spacing: float = 1.0) -> trimesh.Trimesh:
    """A flat disk in the z = 0 plane, centred at the origin (mm)."""
    xy = disk_points(radius, spacing)
    faces = Delaunay(xy).simplices
    return trimesh.Trimesh(np.column_stack([xy, np.zeros(len(xy))]), faces, process=False)


def spherical_cap(
    base_radius: float = 25.0, height: float = 10.0, spacing: float = 1.0
) -> trimesh.Trimesh:
    """A spherical cap (dome) over a disk, apex up at ``z = height``, rim at z = 0 (mm).

    Sphere radius ``R = (a² + h²) / (2h)`` for base radius ``a`` and height ``h``; the disk
    triangulation is lifted onto the sphere at equal polar-angle steps so the rim is an
    exact circle.
    """
    sphere = (base_radius**2 + height**2) / (2.0 * height)
    xy = disk_points(base_radius, spacing)
    faces = Delaunay(xy).simplices
    r = np.linalg.norm(xy, axis=1)
    theta0 = np.arcsin(base_radius / sphere)
    theta = theta0 * r / base_radius  # equal geodesic steps
    scale = np.divide(sphere * np.sin(theta), r, out=np.ones_like(r), where=r > 0)
    z = sphere * np.cos(theta) - (sphere - height)
    vertices = np.column_stack([xy * scale[:, None], z])
    return trimesh.Trimesh(vertices, faces, process=False)


def saddle(
    half_width: float = 20.0, curvature: float = 60.0, spacing: float = 1.0, round_: bool = True
) -> trimesh.Trimesh:
    """A hyperbolic paraboloid ``z = (x² - y²) / curvature`` over a disk or a square (mm)."""
    if round_:
        xy = disk_points(half_width, spacing)
    else:
        n = max(2, int(np.ceil(2.0 * half_width / spacing)) + 1)
        g = np.linspace(-half_width, half_width, n)
        gx, gy = np.meshgrid(g, g)
        xy = np.column_stack([gx.ravel(), gy.ravel()])
    faces = Delaunay(xy).simplices
    z = (xy[:, 0] ** 2 - xy[:, 1] ** 2) / curvature
    return trimesh.Trimesh(np.column_stack([xy, z]), faces, process=False)


def asymmetric_patch(size: float = 40.0, spacing: float = 1.0) -> trimesh.Trimesh:
    """A curved patch with no symmetry at all: any sign hypothesis but one is wrong (mm).

    A disk of diameter ``size`` warped into a lopsided, egg-like outline and lifted to
    ``z = c (0.5 x² + 0.3 x y - 0.25 y²) + c² (0.25 x³ + 0.15 y³)`` with ``c = 2 / size``
    mm⁻¹ (so the shape keeps its proportions at any size).
    """
    r = size / 2.0
    xy = disk_points(r, spacing)
    u, w = xy[:, 0] / r, xy[:, 1] / r
    xy = np.column_stack([r * u * (1.0 + 0.25 * u), r * w * (0.65 + 0.2 * u + 0.1 * w)])
    faces = Delaunay(xy).simplices
    c = 2.0 / size
    x, y = xy[:, 0], xy[:, 1]
    z = (
        size
        * (
            0.5 * (c * x) ** 2
            + 0.3 * (c * x) * (c * y)
            - 0.25 * (c * y) ** 2
            + 0.25 * (c * x) ** 3
            + 0.15 * (c * y) ** 3
        )
        / 4.0
    )
    return trimesh.Trimesh(np.column_stack([xy, z]), faces, process=False)
