"""
exports.py
----------

Write a design's files: the 1-bit exposure PNG (DPI = panel pitch), FOLD 1.2 (crease
pattern key frame + folded frame, ``pmt:`` fields), SVG (rods, mountain/valley creases,
dimensions) and ``design.json`` (parameters, residuals, sizes, timings, versions).

The printer job (Anycubic ``.pm3n``) is written by the device layer's job writer from
the same bitmap; this module never knows a job format.
"""

from __future__ import annotations

import json
import logging
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from pmt_lab import __version__
from pmt_lab.design.frames import design_to_lcd
from pmt_lab.design.geometry import boundary_loops
from pmt_lab.design.pipeline import Design
from pmt_lab.design.tessellation import CLASS_NAMES
from pmt_lab.drivers.printer.job import build_job
from pmt_lab.printers import get_profile

logger = logging.getLogger(__name__)

#: Origami Simulator / FOLD colours: mountain red, valley blue.
MOUNTAIN_COLOUR = "#e02020"
VALLEY_COLOUR = "#2050e0"


def write_png(design: Design, path: Path) -> Path:
    """Write the exposure bitmap as a 1-bit PNG whose DPI is the panel's pitch."""
    dpi = design.grid.dpi
    design.raster.image().save(path, format="PNG", dpi=(dpi, dpi), optimize=True)
    return path


def fold_dict(design: Design) -> dict[str, Any]:
    """The design as a FOLD 1.2 object (key frame: flat crease pattern, design frame, mm).

    Fold angles are degrees, positive for valleys, 0 on the boundary. Custom fields:
    ``edges_pmt:material`` (``rod`` / ``membrane``), ``edges_pmt:class`` (crease class),
    ``edges_pmt:rodFraction`` (1 rod, 0 membrane, k on perimeter segment edges),
    ``frame_pmt:shrink`` and ``frame_pmt:lcdScale`` (LCD length / design length).
    """
    tess = design.tessellation
    topo = tess.topo
    mats = design.materials
    ratios = design.parameters.ratios
    rod_edges = {tuple(sorted(r.ends)) for r in mats.rods if not r.closed and min(r.ends) >= 0}
    fraction = np.array([1.0 if tuple(e) in rod_edges else 0.0 for e in topo.edges.tolist()])
    index = {tuple(e): i for i, e in enumerate(topo.edges.tolist())}
    for seg in mats.segments:
        for u, v in zip(seg.vertices[:-1], seg.vertices[1:], strict=True):
            fraction[index[(min(u, v), max(u, v))]] = seg.k
    if mats.perimeter == "full":
        loop = boundary_loops(topo)[0]
        for u, v in zip(loop.tolist(), np.roll(loop, -1).tolist(), strict=True):
            fraction[index[(min(u, v), max(u, v))]] = 1.0
    material = ["rod" if f >= 1.0 else "membrane" if f <= 0.0 else "partial" for f in fraction]
    flat = design.flat.vertices
    return {
        "file_spec": 1.2,
        "file_creator": f"pmt-lab {__version__}",
        "file_classes": ["singleModel"],
        "frame_title": f"PMT design: {design.target.name}, perimeter {mats.perimeter}",
        "frame_classes": ["creasePattern"],
        "frame_attributes": ["2D", "manifold", "orientable"],
        "frame_unit": "mm",
        "vertices_coords": np.round(flat, 9).tolist(),
        "edges_vertices": topo.edges.tolist(),
        "edges_assignment": mats.assignment,
        "edges_foldAngle": np.round(np.degrees(mats.fold_angle), 9).tolist(),
        "faces_vertices": tess.faces.tolist(),
        "edges_pmt:material": material,
        "edges_pmt:class": [CLASS_NAMES[c] for c in tess.edge_class.tolist()],
        "edges_pmt:rodFraction": np.round(fraction, 6).tolist(),
        "frame_pmt:shrink": ratios.to_dict(),
        "frame_pmt:lcdScale": 1.0 / ratios.rod,
        "file_frames": [
            {
                "frame_classes": ["foldedForm"],
                "frame_attributes": ["3D", "manifold", "orientable"],
                "frame_parent": 0,
                "frame_inherit": True,
                "vertices_coords": np.round(design.solution.vertices, 9).tolist(),
            }
        ],
    }


def validate_fold(fold: dict[str, Any]) -> list[str]:
    """Check a FOLD object the way readers rely on; returns the problems found.

    Checks: spec version, array lengths agree, indices in range, faces counter-clockwise
    in the 2D key frame, assignments among B/M/V/F/U/C/J and agreeing with the sign of
    ``edges_foldAngle`` (valley > 0, mountain < 0, boundary 0), boundary edges have one
    face.
    """
    problems = []
    if fold.get("file_spec") != 1.2:
        problems.append("file_spec is not 1.2")
    coords = np.asarray(fold["vertices_coords"], dtype=np.float64)
    edges = np.asarray(fold["edges_vertices"], dtype=np.int64)
    faces = np.asarray(fold["faces_vertices"], dtype=np.int64)
    assignment = fold["edges_assignment"]
    angle = np.asarray(fold["edges_foldAngle"], dtype=np.float64)
    if not (len(edges) == len(assignment) == len(angle)):
        problems.append("edges_* arrays differ in length")
    if edges.min() < 0 or edges.max() >= len(coords) or faces.max() >= len(coords):
        problems.append("a vertex index is out of range")
    tri = coords[faces][:, :, :2]
    signed = (tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1]) - (
        tri[:, 1, 1] - tri[:, 0, 1]
    ) * (tri[:, 2, 0] - tri[:, 0, 0])
    if np.any(signed <= 0):
        problems.append(f"{int(np.sum(signed <= 0))} faces are not counter-clockwise")
    for i, (a, t) in enumerate(zip(assignment, angle.tolist(), strict=True)):
        if a not in {"B", "M", "V", "F", "U", "C", "J"}:
            problems.append(f"edge {i}: unknown assignment {a!r}")
        elif (a == "M" and not t < 0) or (a == "V" and not t > 0) or (a == "B" and t != 0):
            problems.append(f"edge {i}: assignment {a} disagrees with fold angle {t:g}")
    # boundary edges are exactly those with one face
    count: dict[tuple[int, int], int] = {}
    for f in faces.tolist():
        for k in range(3):
            key = (min(f[k], f[(k + 1) % 3]), max(f[k], f[(k + 1) % 3]))
            count[key] = count.get(key, 0) + 1
    for i, (e, a) in enumerate(zip(edges.tolist(), assignment, strict=True)):
        if (count.get((min(e), max(e)), 0) == 1) != (a == "B"):
            problems.append(f"edge {i}: boundary flag and assignment {a} disagree")
            break
    return problems


def write_fold(design: Design, path: Path) -> Path:
    """Write the FOLD 1.2 file (``.fold``, JSON)."""
    path.write_text(json.dumps(fold_dict(design)), encoding="utf-8")
    return path


def svg_text(design: Design) -> str:
    """The crease pattern as SVG in the LCD frame (mm): membrane outline, rods, M/V
    creases in red/blue, and the pattern's dimensions."""
    ratios = design.parameters.ratios
    tess = design.tessellation
    topo = tess.topo
    lcd = design_to_lcd(design.flat.vertices, ratios)
    lo, hi = lcd.min(axis=0), lcd.max(axis=0)
    pad = 8.0
    width, height = hi - lo + 2 * pad
    height += 6.0  # room for the width dimension below the pattern

    def xy(p: np.ndarray) -> str:
        return f"{p[0] - lo[0] + pad:.4f},{hi[1] - p[1] + pad:.4f}"

    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.3f}mm" height="{height:.3f}mm"'
        f' viewBox="0 0 {width:.3f} {height:.3f}">',
        f"<title>PMT design {design.target.name} (perimeter {design.materials.perimeter})</title>",
        '<rect width="100%" height="100%" fill="white"/>',
    ]
    loop = boundary_loops(topo)[0]
    outline = " ".join(xy(p) for p in lcd[loop])
    parts.append(
        f'<polygon points="{outline}" fill="#f2efe6" stroke="#888" stroke-width="0.1"'
        ' id="membrane"/>'
    )
    parts.append(
        '<g id="rods" stroke="#202020" stroke-linecap="round" stroke-linejoin="round"'
        f' fill="none" stroke-width="{design.parameters.rod_width:.4f}" opacity="0.55">'
    )
    for rod in design.materials.rods:
        pts = design_to_lcd(rod.points, ratios)
        tag = "polygon" if rod.closed else "polyline"
        parts.append(f'<{tag} points="{" ".join(xy(p) for p in pts)}"/>')
    parts.append("</g>")
    for label, colour in (("M", MOUNTAIN_COLOUR), ("V", VALLEY_COLOUR)):
        parts.append(
            f'<g id="{"mountains" if label == "M" else "valleys"}" stroke="{colour}"'
            ' stroke-width="0.08">'
        )
        for e, a in enumerate(design.materials.assignment):
            if a == label:
                p, q = lcd[topo.edges[e]]
                parts.append(
                    f'<line x1="{xy(p).split(",")[0]}" y1="{xy(p).split(",")[1]}"'
                    f' x2="{xy(q).split(",")[0]}" y2="{xy(q).split(",")[1]}"/>'
                )
        parts.append("</g>")
    # dimensions: a line under the pattern and one to its left
    w_mm, h_mm = hi - lo
    y_dim = hi[1] - lo[1] + pad + 4.0
    parts.append(
        '<g id="dimensions" stroke="black" stroke-width="0.15" font-size="3"'
        ' font-family="sans-serif">'
    )
    parts.append(f'<line x1="{pad:.3f}" y1="{y_dim:.3f}" x2="{pad + w_mm:.3f}" y2="{y_dim:.3f}"/>')
    parts.append(
        f'<line x1="{pad - 4:.3f}" y1="{pad:.3f}" x2="{pad - 4:.3f}" y2="{pad + h_mm:.3f}"/>'
    )
    parts.append(
        f'<text x="{pad + w_mm / 2:.3f}" y="{y_dim + 3.5:.3f}" text-anchor="middle"'
        f' stroke="none">{w_mm:.1f} mm</text>'
    )
    parts.append(
        f'<text x="{pad - 5:.3f}" y="{pad + h_mm / 2:.3f}" text-anchor="middle" stroke="none"'
        f' transform="rotate(-90 {pad - 5:.3f} {pad + h_mm / 2:.3f})">{h_mm:.1f} mm</text>'
    )
    parts.append("</g>")
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def write_svg(design: Design, path: Path) -> Path:
    """Write the SVG crease pattern."""
    path.write_text(svg_text(design), encoding="utf-8")
    return path


def _versions() -> dict[str, str]:
    versions = {"pmt-lab": __version__, "python": platform.python_version()}
    for name in ("numpy", "scipy", "trimesh", "pillow", "shapely"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "missing"
    return versions


def _material_record(material: Any, ratios: Any) -> dict[str, Any]:
    """The forward model's material assumptions as design.json keeps them: the given
    model (default: the paper's) with the design's shrink ratios."""
    from pmt_lab.morph.material import MaterialModel

    model = material if material is not None else MaterialModel()
    record: dict[str, Any] = model.with_values(
        rod_ratio=ratios.rod, membrane_ratio=ratios.membrane, swelling=ratios.swelling
    ).record()
    return record


def report_dict(design: Design, files: dict[str, str | None]) -> dict[str, Any]:
    """Everything about a design as a JSON-ready dict (the content of design.json)."""
    params = design.parameters
    ratios = params.ratios
    sol = design.solution
    flat = design.flat
    mats = design.materials
    tess = design.tessellation
    lcd_w, lcd_h = design.lcd_size
    design_w, design_h = flat.size
    pitch = design.grid.pitch
    rod_area = float(design.raster.pixels.sum()) * pitch**2
    counts = {
        name: int(np.sum(tess.topo.interior_edge & (tess.edge_class == c)))
        for c, name in enumerate(CLASS_NAMES)
    }
    return {
        "target": {
            "name": design.target.name,
            "parameters": design.target.parameters,
            "diagonal_mm": design.target.diagonal,
            "mean_edge_mm": design.target.mean_edge,
            "vertices": len(design.target.vertices),
            "faces": len(design.target.faces),
        },
        "parameters": {
            "perimeter": params.perimeter,
            "printer": params.printer,
            "shrink": params.shrink,
            "apex_offset": design.apex_offset,
            "apex_offset_searched": params.apex_offset is None,
            "budget_fill": params.budget_fill,
            "rod_width_mm": params.rod_width,
            "end_mode": params.end_mode,
            "end_gap_mm": params.end_gap,
            "partial_placement": params.placement,
            "max_fold_angle_deg": params.max_fold_angle_deg,
            "boundary_chain_ratio": params.boundary_chain_ratio,
            "boundary_stars": bool(tess.parameters.boundary_stars),
            "split_boundary_stars": bool(tess.parameters.split_boundary_stars),
            "truncate": params.truncate,
            "twist_deg": params.twist_deg,
            "full_method": params.full_method,
        },
        "perimeter_method": design.perimeter_method,
        "perimeter_fallback": design.perimeter_fallback,
        "remedies": design.remedies,
        "shrink_ratios": ratios.to_dict(),
        "material_model": _material_record(params.material, ratios),
        "printer": design.grid.to_dict(),
        "tessellation": {
            "vertices": len(tess.vertices),
            "faces": len(tess.faces),
            "edges": len(tess.topo.edges),
            "creases_per_class": counts,
            "class_assignment": mats.class_signs,
        },
        "solver": {
            "iterations": sol.iterations,
            "developability_residual_rad": sol.developability_residual,
            "rigidity_residual": sol.rigidity_residual,
            "perimeter_residual_rad": sol.perimeter_residual,
            "fit_rms_mm": sol.fit_rms,
            "fit_max_mm": sol.fit_max,
            "active_fold_limits": sol.active_limits,
            "seconds": sol.seconds,
        },
        "unfold": {
            "placement_disagreement": flat.disagreement,
            "edge_length_error": flat.length_error,
            "min_signed_area": flat.min_signed_area,
            "overlap": flat.overlap,
        },
        "pattern_size_mm": [lcd_w, lcd_h],
        "pattern_size_design_frame_mm": [design_w, design_h],
        "pattern_to_target_ratio": design.pattern_ratio,
        "polygon_spread_ratio": design.spread_ratio,
        "budget_measure": "polygon spread (LCD / target)",
        "budget_ratio_limit": ratios.budget_ratio,
        "budget_ok": design.budget_ok,
        "budget_trials": [{"apex_offset": o, "ratio": r} for o, r in design.budget_trials],
        "parent_coupon_min_mm": [lcd_w / ratios.swelling, lcd_h / ratios.swelling],
        "rod_area_mm2": rod_area,
        "rod_area_fraction": rod_area / (lcd_w * lcd_h),
        "raster": {
            "components": design.raster.components,
            "expected_components": design.raster.expected_components,
            "rod_width_px": list(design.raster.width_px),
            "rotated_90": design.raster.rotated,
            "dropped_rods": design.raster.dropped,
            "ring_closed": design.raster.ring_closed,
        },
        "perimeter_segments": [
            {
                "vertices": list(s.vertices),
                "l1_mm": s.l1,
                "lt_mm": s.lt,
                "k": s.k,
                "k_raw": s.k_raw,
                "feasible": s.feasible,
            }
            for s in mats.segments
        ],
        "perimeter_segments_infeasible": int(sum(not s.feasible for s in mats.segments)),
        "timings_s": design.timings,
        "versions": _versions(),
        "files": files,
    }


def write_job(design: Design, path_stem: Path, exposure: float) -> Path:
    """Write the printer job (the profile's native format) for the design's bitmap.

    Parameters
    ----------
    design
        The finished design; its raster is the LCD image as seen from above.
    path_stem
        Folder and file stem; the profile's extension is added.
    exposure
        Exposure time stored in the job, s.
    """
    profile = get_profile(design.grid.name)
    job = build_job(profile, design.raster.pixels, exposure, path_stem.name)
    path = path_stem.with_name(job.filename)
    path.write_bytes(job.data)
    return path


def write_all(
    design: Design, out_dir: Path, stem: str = "design", exposure: float = 85.0
) -> dict[str, str | None]:
    """Write PNG, FOLD, SVG, the printer job and design.json into ``out_dir``.

    Returns the files' paths by role (``png``, ``fold``, ``svg``, ``job``, ``report``).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, str | None] = {
        "png": str(write_png(design, out_dir / f"{stem}.png")),
        "fold": str(write_fold(design, out_dir / f"{stem}.fold")),
        "svg": str(write_svg(design, out_dir / f"{stem}.svg")),
        "job": str(write_job(design, out_dir / stem, exposure)),
        "report": str(out_dir / "design.json"),
    }
    report = report_dict(design, files)
    (out_dir / "design.json").write_text(json.dumps(report, indent=2), encoding="utf-8")
    logger.info("wrote %s", ", ".join(v for v in files.values() if v))
    return files
