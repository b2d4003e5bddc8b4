"""Deviation maps of a 1 M-vertex noisy scan: the z-buffer renderer against the sampling
renderer it replaced, and STL import by the readers at hand.

Rows, all in the same run:

- per view (top, front, oblique at 520 px), the wall time of the old renderer
  (:func:`sampled_render_view`, kept below unchanged) and of ``maps.render_view``
  (its first call loads the compiled kernel from numba's cache, or compiles it);
- how many pixels differ between the two pictures: drawn by only one of them (the
  silhouette), and among pixels both draw, those whose colour differs by more than 1/255,
  by more than 1/16 of the range in some channel (e.g. a neighbouring face's shade), and
  the largest difference;
- the whole map figure (three views, colour bar, PNG written) with each renderer;
- STL import of the same scan written as binary STL (the scanner's format): trimesh's
  parser against numpy alone reading the records in place, then the
  merge of repeated corners that every STL needs (``clean_mesh``).

Goal (issue 21): maps in ≤ 2 s; the same picture within a pixel's colour. The machine is
shared: the load average is printed next to the numbers.
"""

from __future__ import annotations

import importlib.util
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmt_lab.evaluation import maps
from pmt_lab.evaluation.maps import COLORMAP, VIEWS


def _sibling(name: str) -> Any:
    path = Path(__file__).resolve().parent / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def sampled_render_view(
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
    """The deviation maps' renderer before the z-buffer (kept to compare pictures):
    every face longer than 0.9 px sampled on a barycentric grid, the nearest sample wins
    each pixel.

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

    cam = (np.asanyarray(vertices, dtype=np.float64) - center) @ view.T
    f = np.asanyarray(faces, dtype=np.int64)
    val = np.asanyarray(values, dtype=np.float64)
    tri = cam[f]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1)
    facing = np.abs(normal[:, 2]) / np.where(length > 0, length, 1.0)
    shade = 0.55 + 0.45 * facing  # two-sided Lambert, light at the eye; keeps hues legible
    edge_px = scale * np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    # Vertex samples alone leave no holes where edges are under a pixel; longer faces
    # get a barycentric grid with steps of at most 0.9 px.
    level = np.clip(np.ceil(edge_px / 0.9), 1, 40).astype(np.int64)

    # Every vertex is one sample (shaded like its faces on average); faces larger than
    # a pixel are sampled on a barycentric grid fine enough to leave no holes.
    count = np.bincount(f.ravel(), minlength=len(cam)).astype(np.float64)
    vertex_shade = np.bincount(f.ravel(), weights=np.repeat(shade, 3), minlength=len(cam))
    vertex_shade = np.where(count > 0, vertex_shade / np.maximum(count, 1.0), 1.0)
    referenced = count > 0
    xs, ys, zs = [cam[referenced, 0]], [cam[referenced, 1]], [cam[referenced, 2]]
    vs, ss = [val[referenced]], [vertex_shade[referenced]]
    for s in np.unique(level[level > 1]):
        group = np.flatnonzero(level == s)
        i, j = np.meshgrid(np.arange(s + 1), np.arange(s + 1))
        keep = i + j <= s
        w = np.column_stack([1.0 - (i[keep] + j[keep]) / s, i[keep] / s, j[keep] / s])
        pts = np.einsum("kc,gcd->gkd", w, tri[group])  # (g, k, 3)
        vals = val[f[group]] @ w.T  # (g, k)
        xs.append(pts[..., 0].ravel())
        ys.append(pts[..., 1].ravel())
        zs.append(pts[..., 2].ravel())
        vs.append(vals.ravel())
        ss.append(np.repeat(shade[group], len(w)))
    x, y, z = np.concatenate(xs), np.concatenate(ys), np.concatenate(zs)
    v, sh = np.concatenate(vs), np.concatenate(ss)
    col = np.floor(x * scale + size / 2.0).astype(np.int64)
    row = np.floor(size / 2.0 - y * scale).astype(np.int64)
    inside = (col >= 0) & (col < size) & (row >= 0) & (row < size)
    key = (row * size + col)[inside]
    depth = z[inside]
    # Per pixel, the sample nearest the viewer first: one float sort on pixel index plus
    # a depth fraction in [0, 1) (nearest = smallest fraction).
    span = float(depth.max() - depth.min()) if len(depth) else 1.0
    fraction = (
        (depth.max() - depth) / (span * (1.0 + 1e-9) if span > 0 else 1.0) if len(depth) else depth
    )
    order = np.argsort(key + 0.999 * fraction, kind="stable")
    first = order[np.r_[True, key[order][1:] != key[order][:-1]]]
    image = np.ones((size * size, 3))
    rgb = colormaps[cmap](np.clip(v[inside][first] / vmax, 0.0, 1.0))[:, :3]
    image[key[first]] = rgb * sh[inside][first][:, None]
    return image.reshape(size, size, 3)


def _numpy_stl(path: Path) -> tuple[NDArray[np.float32], NDArray[np.int64]]:
    """Binary STL parsed by numpy alone (the peer of trimesh's reader): 80-byte header,
    uint32 count, 50-byte records of normal, three corners (float32) and attribute."""
    data = path.read_bytes()
    count = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    record = np.dtype([("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
    corners = np.frombuffer(data, dtype=record, count=count, offset=84)["v"]
    faces = np.arange(3 * count, dtype=np.int64).reshape(count, 3)
    return corners.reshape(-1, 3), faces


def _compare(old: NDArray[np.float64], new: NDArray[np.float64]) -> dict[str, float]:
    """Pixels where the pictures differ: drawn by one only; a new colour outside the range
    of the old picture's colours in the 3 × 3 pixels around it (per channel, by more than
    1/255 and more than 1/16); and plainly, pixel against pixel, by more than 1/16."""
    drawn_old = (old < 1.0).any(axis=-1)
    drawn_new = (new < 1.0).any(axis=-1)
    either = drawn_old | drawn_new
    pad = np.pad(old, ((1, 1), (1, 1), (0, 0)), mode="edge")
    h, w = old.shape[:2]
    around = np.stack([pad[i : i + h, j : j + w] for i in range(3) for j in range(3)])
    beyond = np.maximum(around.min(axis=0) - new, new - around.max(axis=0)).max(axis=-1)[either]
    plain = np.abs(old - new).max(axis=-1)[either]
    return {
        "pixels drawn by either": float(either.sum()),
        "drawn by one only (silhouette)": float((drawn_old ^ drawn_new).sum()),
        "outside old 3x3 colours by > 1/255": float((beyond > 1.0 / 255).sum()),
        "outside old 3x3 colours by > 1/16": float((beyond > 1.0 / 16).sum()),
        "pixel vs pixel differs by > 1/16": float((plain > 1.0 / 16).sum()),
    }


def _views(
    rows: list[tuple[str, float, str]],
    label: str,
    v: NDArray[np.float64],
    f: NDArray[np.int64],
    pct: NDArray[np.float64],
) -> None:
    size, top = 520, 5.0
    center = (v.max(axis=0) + v.min(axis=0)) / 2.0
    radius = float(np.linalg.norm(v - center, axis=1).max())
    scale = 0.95 * size / (2.0 * radius)
    for name in maps.DEFAULT_VIEWS:
        c0, t0 = time.process_time(), time.perf_counter()
        old = sampled_render_view(v, f, pct, VIEWS[name], center, scale, size, top)
        c1, t1 = time.process_time(), time.perf_counter()
        new = maps.render_view(v, f, pct, VIEWS[name], center, scale, size, top)
        c2, t2 = time.process_time(), time.perf_counter()
        rows.append((f"[{label} {name}] old sampling renderer: wall", t1 - t0, "s"))
        rows.append((f"[{label} {name}] old sampling renderer: CPU", c1 - c0, "s"))
        rows.append((f"[{label} {name}] z-buffer renderer: wall", t2 - t1, "s"))
        rows.append((f"[{label} {name}] z-buffer renderer: CPU", c2 - c1, "s"))
        for what, value in _compare(old, new).items():
            rows.append((f"[{label} {name}] {what}", value, "px"))


def main() -> list[tuple[str, float, str]]:
    """Run the benchmark; rows of (what, value, unit)."""
    import trimesh

    from pmt_lab.evaluation import synthetic
    from pmt_lab.evaluation.meshes import clean_mesh, load_mesh
    from pmt_lab.simulators.scanner import write_stl

    bench = _sibling("bench_evaluation")
    rows: list[tuple[str, float, str]] = [("load average (1 min) at start", os.getloadavg()[0], "")]
    target = bench._target()
    diagonal = float(np.linalg.norm(target.extents))
    scan = bench._scan(target, posed=False)
    smooth = synthetic.spherical_cap(bench.BASE, bench.HEIGHT, spacing=0.23 * np.sqrt(0.05))
    t0 = time.perf_counter()
    maps.render_view(np.eye(3), [[0, 1, 2]], np.zeros(3), VIEWS["top"], np.zeros(3), 1.0, 8, 1.0)
    rows.append(
        ("z-buffer kernels: first call (cache load or compile)", time.perf_counter() - t0, "s")
    )
    sphere = (bench.BASE**2 + bench.HEIGHT**2) / (2.0 * bench.HEIGHT)
    meshes = {"noisy 1 M scan": scan, "smooth dome": smooth}
    for label, mesh in meshes.items():
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
        rows.append((f"[{label}] vertices", float(len(v)), ""))
        rows.append((f"[{label}] faces", float(len(f)), ""))
        # The deviation's stand-in: height above or below the target's sphere, % of diagonal.
        r = np.minimum(np.linalg.norm(v[:, :2], axis=1), bench.BASE)
        cap = np.sqrt(sphere**2 - r**2) - (sphere - bench.HEIGHT)
        pct = 100.0 * np.abs(v[:, 2] - cap) / diagonal + (0.0 if mesh is scan else 0.8 * r / 20.8)
        _views(rows, label, v, f, pct)
    v = np.asarray(scan.vertices, dtype=np.float64)
    f = np.asarray(scan.faces, dtype=np.int64)
    r = np.minimum(np.linalg.norm(v[:, :2], axis=1), bench.BASE)
    pct = 100.0 * np.abs(v[:, 2] - (np.sqrt(sphere**2 - r**2) - (sphere - bench.HEIGHT))) / diagonal
    with tempfile.TemporaryDirectory() as tmp:
        original = maps.render_view
        for label, renderer in (("old", sampled_render_view), ("z-buffer", original)):
            maps.render_view = renderer
            try:
                c0, t0 = time.process_time(), time.perf_counter()
                fig = maps.render_deviation_figure(v, f, pct, title="bench")
                maps.save_figure(fig, Path(tmp) / f"map-{label}.png")
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            finally:
                maps.render_view = original
            rows.append((f"map figure (3 views, PNG), {label} renderer: wall", wall, "s"))
            rows.append((f"map figure (3 views, PNG), {label} renderer: CPU", cpu, "s"))
        stl = Path(tmp) / "scan.stl"
        write_stl(scan, stl)
        rows.append(("binary STL size", stl.stat().st_size / 1e6, "MB"))
        for rep in range(2):
            tag = f"[STL run {rep + 1}]"
            t0 = time.perf_counter()
            with stl.open("rb") as fh:
                parsed = trimesh.exchange.stl.load_stl(fh)
            t1 = time.perf_counter()
            corners, _ = _numpy_stl(stl)
            t2 = time.perf_counter()
            assert np.array_equal(corners, parsed["vertices"])
            rows.append((f"{tag} parse: trimesh load_stl", t1 - t0, "s"))
            rows.append((f"{tag} parse: numpy alone (float32, as trimesh)", t2 - t1, "s"))
            c0, t0 = time.process_time(), time.perf_counter()
            mesh = load_mesh(stl)
            c1, t1 = time.process_time(), time.perf_counter()
            clean_mesh(mesh)
            c2, t2 = time.process_time(), time.perf_counter()
            rows.append((f"{tag} load_mesh (as evaluate reads it): wall", t1 - t0, "s"))
            rows.append((f"{tag} load_mesh: CPU", c1 - c0, "s"))
            rows.append((f"{tag} clean_mesh (corners merged, pieces): wall", t2 - t1, "s"))
            rows.append((f"{tag} clean_mesh: CPU", c2 - c1, "s"))
    rows.append(("load average (1 min) at end", os.getloadavg()[0], ""))
    return rows
