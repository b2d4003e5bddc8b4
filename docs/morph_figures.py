"""Regenerate the pictures of docs/morph.md: ``.venv/bin/python docs/morph_figures.py``.

Two films: a disk with six radial rods (bitmap -> e-cone, seconds) and the built-in dome
designed with two hexagonal rings (design -> morph, about two minutes).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PolyCollection
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from PIL import Image, ImageDraw

from pmt_lab.design.exports import write_all
from pmt_lab.design.pipeline import DesignParameters, design
from pmt_lab.design.targets import builtin_target
from pmt_lab.morph import MorphResult, morph_bitmap, morph_design

OUT = Path(__file__).resolve().parent / "img"
PITCH = 0.05


def radial_bitmap() -> tuple[np.ndarray, np.ndarray]:
    """Six radial rods in a 15 mm disk, and the disk outline (bitmap frame, mm)."""
    size = 340
    image = Image.new("1", (size, size), 0)
    draw = ImageDraw.Draw(image)
    c = size / 2
    for k in range(6):
        a = np.pi * k / 3
        draw.line(
            [(c + 30 * np.cos(a), c + 30 * np.sin(a)), (c + 140 * np.cos(a), c + 140 * np.sin(a))],
            fill=1,
            width=8,
        )
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    outline = np.column_stack([c * PITCH + 7.5 * np.cos(t), c * PITCH + 7.5 * np.sin(t)])
    return np.asarray(image, dtype=bool), outline


def panel(fig: plt.Figure, where: int, result: MorphResult, title: str) -> None:
    """Flat mesh (rods dark) and dried shape side by side."""
    ax = fig.add_subplot(2, 2, where)
    tri = result.flat[result.faces]
    colours = np.where(result.rod[:, None], [[0.15, 0.15, 0.15, 1]], [[0.93, 0.86, 0.62, 1]])
    ax.add_collection(PolyCollection(tri, facecolors=colours, edgecolors="0.55", linewidths=0.15))
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_title(f"{title}: flat film, {len(result.faces)} triangles", fontsize=8)
    ax.tick_params(labelsize=6)
    ax3 = fig.add_subplot(2, 2, where + 1, projection="3d")
    v = result.vertices
    poly = Poly3DCollection(v[result.faces], facecolors=colours, edgecolors="0.4", linewidths=0.1)
    ax3.add_collection3d(poly)
    lo, hi = v.min(axis=0), v.max(axis=0)
    mid, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    ax3.set_xlim(mid[0] - half, mid[0] + half)
    ax3.set_ylim(mid[1] - half, mid[1] + half)
    ax3.set_zlim(mid[2] - half, mid[2] + half)
    ax3.view_init(elev=28, azim=-60)
    rep = result.report
    dev = (
        f", mean dev. {rep.mean_deviation_pct:.1f} %" if rep.mean_deviation_pct is not None else ""
    )
    ax3.set_title(
        f"dried (r = {rep.rod_ratio}, s = {rep.membrane_ratio}){dev}, "
        f"{np.ptp(v[:, 2]):.1f} mm tall",
        fontsize=8,
    )
    ax3.tick_params(labelsize=6)


def main() -> None:
    """Write docs/img/morph.png."""
    OUT.mkdir(exist_ok=True)
    bitmap, outline = radial_bitmap()
    cone = morph_bitmap(bitmap, PITCH, resolution=1.0, outline_mm=outline)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "dome"
        write_all(design(builtin_target("dome", rings=2), DesignParameters()), folder)
        dome = morph_design(folder, resolution="coarse")
    fig = plt.figure(figsize=(9, 8.5), dpi=120)
    panel(fig, 1, cone, "radial rods (bitmap)")
    panel(fig, 3, dome, "dome, 2 rings (design)")
    fig.tight_layout()
    fig.savefig(OUT / "morph.png")
    sys.stderr.write(f"wrote {OUT / 'morph.png'}\n")


if __name__ == "__main__":
    main()
