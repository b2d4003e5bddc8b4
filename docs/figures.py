"""Regenerate the pictures of docs/design.md: ``.venv/bin/python docs/figures.py``.

Draws with Pillow only (crease patterns, raster crops, an orthographic view of the
folded state), so it runs wherever the package does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from pmt_lab.design.frames import design_to_lcd
from pmt_lab.design.geometry import boundary_loops
from pmt_lab.design.pipeline import Design, DesignParameters, design
from pmt_lab.design.targets import builtin_target
from pmt_lab.design.tessellation import SURFACE

OUT = Path(__file__).resolve().parent / "img"


def crease_pattern(d: Design, size: int = 520, label: str = "") -> Image.Image:
    """Membrane outline, rods (dark), mountains (red) and valleys (blue), LCD frame."""
    lcd = design_to_lcd(d.flat.vertices, d.parameters.ratios)
    lo, hi = lcd.min(axis=0), lcd.max(axis=0)
    scale = (size - 40) / float(np.max(hi - lo))

    def px(p: np.ndarray) -> tuple[float, float]:
        return (20 + (p[0] - lo[0]) * scale, 20 + (hi[1] - p[1]) * scale)

    image = Image.new("RGB", (size, size + 24), "white")
    draw = ImageDraw.Draw(image)
    loop = boundary_loops(d.tessellation.topo)[0]
    draw.polygon([px(p) for p in lcd[loop]], fill=(242, 239, 230), outline=(150, 150, 150))
    width = max(2, int(round(d.parameters.rod_width * scale)))
    for rod in d.materials.rods:
        pts = [px(p) for p in design_to_lcd(rod.points, d.parameters.ratios)]
        if rod.closed:
            pts.append(pts[0])
        draw.line(pts, fill=(60, 60, 60), width=width + 2, joint="curve")
    edges = d.tessellation.topo.edges
    for e, a in enumerate(d.materials.assignment):
        if a in "MV":
            colour = (220, 30, 30) if a == "M" else (30, 80, 220)
            draw.line([px(lcd[edges[e, 0]]), px(lcd[edges[e, 1]])], fill=colour, width=1)
    w, h = d.lcd_size
    text = f"{label}  {w:.1f} x {h:.1f} mm, ratio {d.pattern_ratio:.2f}"
    draw.text((10, size), text, fill="black", font=ImageFont.load_default())
    return image


def folded_view(d: Design, size: int = 520, label: str = "") -> Image.Image:
    """Orthographic view of the solved 3D state from the front, tilted 35°."""
    x = d.solution.vertices - d.solution.vertices.mean(axis=0)
    tilt = np.radians(35.0)
    rot = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    y = x @ rot.T
    lo, hi = y[:, :2].min(axis=0), y[:, :2].max(axis=0)
    scale = (size - 40) / float(np.max(hi - lo))
    image = Image.new("RGB", (size, size + 24), "white")
    draw = ImageDraw.Draw(image)
    faces = d.tessellation.faces
    depth = y[faces][:, :, 2].mean(axis=1)
    light = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    tri = y[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    for f in np.argsort(depth):
        shade = 0.35 + 0.65 * abs(float(normals[f] @ light))
        base = (235, 225, 200) if d.tessellation.face_kind[f] == SURFACE else (150, 170, 200)
        colour = tuple(int(c * shade) for c in base)
        pts = [(20 + (p[0] - lo[0]) * scale, 20 + (hi[1] - p[1]) * scale) for p in tri[f]]
        draw.polygon(pts, fill=colour, outline=(90, 90, 90))
    draw.text((10, size), label, fill="black", font=ImageFont.load_default())
    return image


def raster_crop(d: Design, box: tuple[float, float, float, float], label: str) -> Image.Image:
    """A crop of the 1-bit bitmap; ``box`` in fractions of the pattern's pixel extent."""
    rows, cols = np.nonzero(d.raster.pixels)
    r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
    left = int(c0 + box[0] * (c1 - c0))
    right = int(c0 + box[1] * (c1 - c0))
    top = int(r0 + box[2] * (r1 - r0))
    bottom = int(r0 + box[3] * (r1 - r0))
    crop = d.raster.image().crop((left, top, right, bottom)).convert("RGB")
    crop = crop.resize((420, int(420 * (bottom - top) / (right - left))), Image.NEAREST)
    out = Image.new("RGB", (crop.width, crop.height + 24), "white")
    out.paste(crop, (0, 0))
    ImageDraw.Draw(out).text((6, crop.height + 4), label, fill="black")
    return out


def row(images: list[Image.Image]) -> Image.Image:
    """Images side by side."""
    out = Image.new(
        "RGB",
        (sum(i.width for i in images) + 10 * (len(images) - 1), max(i.height for i in images)),
        "white",
    )
    x = 0
    for image in images:
        out.paste(image, (x, 0))
        x += image.width + 10
    return out


def main() -> None:
    """Write every figure into docs/img."""
    OUT.mkdir(parents=True, exist_ok=True)
    designs = {
        name: design(builtin_target(name), DesignParameters())
        for name in ("dome", "saddle", "gyroid")
    }
    row([crease_pattern(d, label=n) for n, d in designs.items()]).save(OUT / "targets.png")
    row([folded_view(d, label=f"{n}: solved 3D state") for n, d in designs.items()]).save(
        OUT / "folded.png"
    )
    saddle = builtin_target("saddle")
    modes = {p: design(saddle, DesignParameters(perimeter=p)) for p in ("none", "partial", "full")}
    row([raster_crop(d, (0.0, 0.45, 0.0, 0.45), f"perimeter {p}") for p, d in modes.items()]).save(
        OUT / "perimeter.png"
    )
    ends = {m: design(saddle, DesignParameters(end_mode=m)) for m in ("joined", "gapped")}
    row([raster_crop(d, (0.4, 0.6, 0.4, 0.6), f"end mode {m}") for m, d in ends.items()]).save(
        OUT / "end_mode.png"
    )
    shrinks = {
        s: design(saddle, DesignParameters(shrink=s, apex_offset=0.5)) for s in (0.3, 0.4, 0.49)
    }
    row([crease_pattern(d, 420, f"shrink {s}") for s, d in shrinks.items()]).save(
        OUT / "shrink.png"
    )
    offsets = {o: design(saddle, DesignParameters(apex_offset=o)) for o in (0.35, 0.45, 0.6)}
    row([crease_pattern(d, 420, f"apex offset {o}") for o, d in offsets.items()]).save(
        OUT / "apex_offset.png"
    )


if __name__ == "__main__":
    main()
