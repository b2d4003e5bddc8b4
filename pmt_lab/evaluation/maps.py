"""
maps.py
-------
Files a technician and a paper need from an evaluation: a coloured PLY, PNG maps from
three views with a 0 % (blue) → 5 % (red) colour bar, the edge-shell profile as a plot
and a CSV table, and the JSON summary.

The PNG maps come from a small z-buffer renderer (orthographic; every triangle is
rasterised once at the pixel centres it covers, the nearest wins each pixel, shading by
the face's angle to the viewer; :mod:`pmt_lab.evaluation.zbuffer`), so a million-vertex
scan renders in well under a second a view without an OpenGL context. matplotlib is used
only through its object API with the Agg canvas: nothing here touches pyplot's global
state or needs a display.
"""

from __future__ import annotations

import csv
import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmt_lab.evaluation.shells import Shell
from pmt_lab.evaluation.tolerances import tol

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from pmt_lab.evaluation.pipeline import EvaluationResult

logger = logging.getLogger(__name__)

#: Colour map of the deviation maps: blue at 0 %, red at the top of the range.
COLORMAP = "jet"

#: View directions: rotation taking target coordinates into camera coordinates
#: (x right, y up, z towards the viewer), as (name, matrix).
_S = np.sqrt(0.5)
VIEWS: dict[str, NDArray[np.float64]] = {
    "top": np.eye(3),
    "front": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "side": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}


def _iso() -> NDArray[np.float64]:
    """Camera looking down at 35° from the front-right."""
    from scipy.spatial.transform import Rotation

    r = Rotation.from_euler("zx", [-35.0, -55.0], degrees=True)
    return np.asarray(r.as_matrix(), dtype=np.float64)


VIEWS["oblique"] = _iso()

#: The three views of a deviation map.
DEFAULT_VIEWS = ("top", "front", "oblique")


def deviation_colors(values_pct: ArrayLike, vmax_pct: float | None = None) -> NDArray[np.uint8]:
    """RGBA colours of deviations, 0 % blue → ``vmax_pct`` red, clipped above.

    Parameters
    ----------
    values_pct : (n,) float
      Deviation in % of the target diagonal.
    vmax_pct : float, optional
      Top of the colour range, % (default ``tol.map_max_fraction``, i.e. 5 %).

    Returns
    -------
    rgba : (n, 4) uint8
    """
    from matplotlib import colormaps

    top = 100.0 * tol.map_max_fraction if vmax_pct is None else vmax_pct
    v = np.clip(np.asanyarray(values_pct, dtype=np.float64) / top, 0.0, 1.0)
    rgba = colormaps[COLORMAP](v)
    return np.asarray(np.round(255.0 * rgba), dtype=np.uint8)


def write_ply(
    path: str | Path,
    vertices: ArrayLike,
    faces: ArrayLike,
    scalars: dict[str, ArrayLike],
    colors: ArrayLike | None = None,
) -> Path:
    """Binary PLY with per-vertex colour and named per-vertex scalar fields.

    CloudCompare loads every extra vertex property as a scalar field (``scalar_*``
    names are its own convention), so the deviation can be re-coloured, thresholded
    and histogrammed there.

    Parameters
    ----------
    path : str or Path
      Output file.
    vertices : (n, 3) float
      Vertex positions, mm (stored as float32: 60 mm at ~4 nm resolution).
    faces : (m, 3) int
      Triangles.
    scalars : dict of str -> (n,) float
      Per-vertex fields; each is stored as ``scalar_<name>`` (float32).
    colors : (n, 3) or (n, 4) uint8, optional
      Vertex colours.

    Returns
    -------
    path : Path
    """
    p = Path(path)
    v = np.asanyarray(vertices, dtype=np.float64)
    f = np.asanyarray(faces, dtype=np.int64)
    fields: list[tuple[str, str]] = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    for name in scalars:
        fields.append((f"scalar_{name}", "<f4"))
    rows = np.zeros(len(v), dtype=fields)
    rows["x"], rows["y"], rows["z"] = v[:, 0], v[:, 1], v[:, 2]
    if colors is not None:
        c = np.asanyarray(colors, dtype=np.uint8)
        rows["red"], rows["green"], rows["blue"] = c[:, 0], c[:, 1], c[:, 2]
    for name, values in scalars.items():
        rows[f"scalar_{name}"] = np.asanyarray(values, dtype=np.float64)
    face_rows = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face_rows["n"] = 3
    face_rows["i"] = f
    kinds = {"<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", "comment pmt-lab deviation map (mm)"]
    header.append(f"element vertex {len(v)}")
    header += [f"property {kinds[t]} {n}" for n, t in fields]
    header += [f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    with p.open("wb") as out:
        out.write(("\n".join(header) + "\n").encode("ascii"))
        out.write(rows.tobytes())
        out.write(face_rows.tobytes())
    return p


def render_view(
    vertices: ArrayLike,
    faces: ArrayLike,
    values: ArrayLike,
    view: NDArray[np.float64],
    center: NDArray[np.float64],
    scale: float,
    size: int,
    vmax: float,
    cmap: str = COLORMAP,
) -> NDArray[np.float64]:
    """Render one orthographic view of a mesh coloured by a per-vertex value.

    Each triangle is rasterised once into a z-buffer
    (:func:`pmt_lab.evaluation.zbuffer.rasterise`): a pixel shows the triangle nearest the
    viewer among those covering its centre, with the value interpolated linearly over it
    at the centre, darkened by a shade that keeps hues legible on steep faces (two-sided
    Lambert with the light at the eye, ``0.55 + 0.45 |cos|``, smoothed over each vertex's
    triangles).

    Parameters
    ----------
    vertices : (n, 3) float
      Vertices, mm.
    faces : (m, 3) int
      Triangles.
    values : (n,) float
      Per-vertex value, interpolated linearly over each face.
    view : (3, 3) float
      Rotation into camera coordinates (x right, y up, z towards the viewer).
    center : (3,) float
      Point shown at the image centre, mm.
    scale : float
      Pixels per mm.
    size : int
      Image width and height, px.
    vmax : float
      Value mapped to the top of the colour map (0 maps to its bottom).
    cmap : str
      matplotlib colour map name (default: the deviation map's).

    Returns
    -------
    image : (size, size, 3) float
      RGB in [0, 1]; white background.
    """
    from matplotlib import colormaps

    from pmt_lab.evaluation.zbuffer import rasterise

    cam = (np.asanyarray(vertices, dtype=np.float64) - center) @ view.T
    value, shade = rasterise(cam, np.asanyarray(values), np.asanyarray(faces), scale, size)
    drawn = np.flatnonzero(np.isfinite(shade))
    image = np.ones((size * size, 3))
    rgb = colormaps[cmap](np.clip(value[drawn] / vmax, 0.0, 1.0))[:, :3]
    image[drawn] = rgb * shade[drawn, None]
    return image.reshape(size, size, 3)


def render_deviation_figure(
    vertices: ArrayLike,
    faces: ArrayLike,
    values_pct: ArrayLike,
    title: str = "",
    views: Sequence[str] = DEFAULT_VIEWS,
    size: int = 520,
    vmax_pct: float | None = None,
) -> Figure:
    """Deviation map from several views side by side, with a colour bar.

    Parameters
    ----------
    vertices : (n, 3) float
      Registered scan vertices (target frame), mm.
    faces : (m, 3) int
      Scan triangles.
    values_pct : (n,) float
      Deviation per vertex, % of the target diagonal.
    title : str
      Figure title.
    views : sequence of str
      Names from `VIEWS`.
    size : int
      Pixels per view.
    vmax_pct : float, optional
      Top of the colour range (default 5 %).

    Returns
    -------
    figure : matplotlib.figure.Figure
      Not yet saved; the caller chooses PNG or PDF.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    top = 100.0 * tol.map_max_fraction if vmax_pct is None else vmax_pct
    v = np.asanyarray(vertices, dtype=np.float64)
    center = (v.max(axis=0) + v.min(axis=0)) / 2.0
    radius = float(np.linalg.norm(v - center, axis=1).max())
    scale = 0.95 * size / (2.0 * radius)
    fig = Figure(figsize=(3.2 * len(views) + 1.2, 3.6), dpi=150, layout="constrained")
    axes = fig.subplots(1, len(views))
    axes_list: list[Axes] = list(np.atleast_1d(axes))
    for ax, name in zip(axes_list, views, strict=True):
        image = render_view(v, faces, values_pct, VIEWS[name], center, scale, size, top)
        ax.imshow(image, interpolation="nearest")
        ax.set_title(name, fontsize=9)
        ax.set_axis_off()
    mappable = ScalarMappable(norm=Normalize(0.0, top), cmap=COLORMAP)
    bar = fig.colorbar(mappable, ax=axes_list, shrink=0.85, extend="max")
    bar.set_label("deviation (% of target bounding-box diagonal)", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_shell_profile(
    shells: Sequence[Shell], title: str = "", ax: Axes | None = None
) -> Figure | None:
    """Mean deviation per edge shell: bars in %, with vertex counts.

    Parameters
    ----------
    shells : sequence of Shell
      From `shells.shell_profile`.
    title : str
      Plot title.
    ax : matplotlib Axes, optional
      Draw into this axes (for composite figures); otherwise a new figure is made.

    Returns
    -------
    figure : matplotlib.figure.Figure or None
      The new figure, or None when drawing into ``ax``.
    """
    from matplotlib.figure import Figure

    fig = None
    if ax is None:
        fig = Figure(figsize=(5.0, 3.2), dpi=150, layout="constrained")
        ax = fig.subplots()
    left = np.array([s.from_mm for s in shells])
    width = np.array([s.to_mm - s.from_mm for s in shells])
    mean = np.array(
        [np.nan if s.mean_deviation_pct is None else s.mean_deviation_pct for s in shells]
    )
    ax.bar(left, np.nan_to_num(mean), width=0.9 * width, align="edge", color="#4477aa")
    for x, w, m, s in zip(left, width, mean, shells, strict=True):
        if s.n:
            ax.annotate(
                f"{s.n}",
                (x + w / 2.0, m),
                textcoords="offset points",
                xytext=(0, 2),
                ha="center",
                fontsize=6,
                color="#555555",
            )
    ax.set_xlabel("distance from the target's free edge (mm)")
    ax.set_ylabel("mean deviation (% of diagonal)")
    ax.set_xlim(0.0, float((left + width).max()) if len(left) else 1.0)
    ax.set_ylim(0.0, max(float(np.nanmax(mean)) * 1.15, 0.1) if np.isfinite(mean).any() else 1.0)
    if title:
        ax.set_title(title, fontsize=9)
    return fig


def write_shell_csv(path: str | Path, shells: Sequence[Shell]) -> Path:
    """The shell table as CSV: from_mm, to_mm, n, mean_deviation_mm, mean_deviation_pct."""
    p = Path(path)
    with p.open("w", newline="", encoding="utf-8") as out:
        writer = csv.writer(out)
        writer.writerow(["from_mm", "to_mm", "n", "mean_deviation_mm", "mean_deviation_pct"])
        for s in shells:
            writer.writerow(
                [
                    f"{s.from_mm:g}",
                    f"{s.to_mm:g}",
                    s.n,
                    "" if s.mean_deviation_mm is None else f"{s.mean_deviation_mm:.6f}",
                    "" if s.mean_deviation_pct is None else f"{s.mean_deviation_pct:.6f}",
                ]
            )
    return p


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Save a figure through the Agg canvas (PNG) or the PDF backend, by suffix."""
    p = Path(path)
    if p.suffix.lower() == ".pdf":
        from matplotlib.backends.backend_pdf import FigureCanvasPdf

        FigureCanvasPdf(fig).print_figure(str(p))
    else:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        FigureCanvasAgg(fig).print_figure(str(p))
    return p


def write_outputs(
    result: EvaluationResult, out_dir: str | Path, stem: str = "evaluation"
) -> dict[str, str]:
    """Write the deviation PLY, map PNG, shell plot and table, and the JSON summary.

    Parameters
    ----------
    result : EvaluationResult
      From `pmt_lab.evaluation.evaluate`.
    out_dir : str or Path
      Folder (created if missing).
    stem : str
      File name prefix.

    Returns
    -------
    files : dict of str -> str
      Paths by kind: ``ply``, ``png``, ``shells_png``, ``shells_csv``, ``json``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    diag = result.diagonal_mm
    pct = 100.0 * result.deviation_mm / diag
    mesh = result.scan_mesh
    files: dict[str, str] = {}
    files["ply"] = str(
        write_ply(
            out / f"{stem}_deviation.ply",
            mesh.vertices,
            mesh.faces,
            {
                "deviation_mm": result.deviation_mm,
                "deviation_pct": pct,
                "signed_deviation_mm": result.signed_deviation_mm,
                "edge_distance_mm": result.edge_distance_mm,
            },
            colors=deviation_colors(pct),
        )
    )
    s = result.stats
    title = (
        f"mean {s.mean_mm:.3f} mm ({s.mean_pct:.2f} %), max {s.max_mm:.3f} mm "
        f"({s.max_pct:.2f} %), diagonal {diag:.1f} mm"
    )
    fig = render_deviation_figure(mesh.vertices, mesh.faces, pct, title=title)
    files["png"] = str(save_figure(fig, out / f"{stem}_map.png"))
    shell_fig = plot_shell_profile(result.shells, title=f"edge shells ({result.edge_metric})")
    assert shell_fig is not None
    files["shells_png"] = str(save_figure(shell_fig, out / f"{stem}_shells.png"))
    files["shells_csv"] = str(write_shell_csv(out / f"{stem}_shells.csv", result.shells))
    json_path = out / f"{stem}.json"
    files["json"] = str(json_path)
    json_path.write_text(json.dumps(result.as_dict(files), indent=2) + "\n", encoding="utf-8")
    logger.info("wrote %s", ", ".join(files.values()))
    return files
