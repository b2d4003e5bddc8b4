"""
geometry.py
-----------

Triangle-mesh topology and the differentiable quantities the solver constrains:
corner angles, vertex angle sums, signed fold (dihedral) angles and edge lengths,
each with an analytic gradient.

Sign convention (FOLD 1.2): a fold angle is positive for a valley (the two faces turn
towards the side their normals point to) and negative for a mountain; 0 is flat.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmt_lab.design.tolerances import tol

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Topology:
    """Edge and adjacency tables of an oriented triangle mesh.

    Attributes
    ----------
    faces : (m, 3) int
        Vertex indices, counter-clockwise seen from the front (normal) side.
    edges : (e, 2) int
        Unique undirected edges, ``edges[:, 0] < edges[:, 1]``.
    edges_faces : (e, 2) int
        For each edge the face where it runs ``u -> v`` as stored in ``hinge``
        (column 0) and the face on the other side (column 1, ``-1`` on the boundary).
    hinge : (e, 4) int
        ``(u, v, p, q)``: the edge runs ``u -> v`` in face ``edges_faces[:, 0]`` whose
        third vertex is ``p``; ``q`` is the third vertex of the other face (``-1``
        on the boundary).
    boundary_vertex : (n,) bool
        Vertices on a boundary edge.
    """

    faces: IntArray
    edges: IntArray
    edges_faces: IntArray
    hinge: IntArray
    boundary_vertex: NDArray[np.bool_]

    @property
    def interior_edge(self) -> NDArray[np.bool_]:
        """(e,) bool: edges with a face on both sides."""
        return np.asarray(self.edges_faces[:, 1] >= 0)


def topology(faces: ArrayLike, n_vertices: int) -> Topology:
    """Build the edge tables of a triangle mesh.

    Parameters
    ----------
    faces : (m, 3) int
        Vertex indices per face.
    n_vertices
        Number of vertices.

    Returns
    -------
    topology
        The tables; raises ``ValueError`` when an edge has more than two faces or two
        faces use it in the same direction (non-manifold or inconsistently oriented).
    """
    faces = np.asanyarray(faces, dtype=np.int64)
    m = len(faces)
    # directed half-edges a -> b of face f, third vertex c
    a = faces.reshape(-1)
    b = np.roll(faces, -1, axis=1).reshape(-1)
    c = np.roll(faces, -2, axis=1).reshape(-1)
    f = np.repeat(np.arange(m), 3)
    key = np.minimum(a, b) * n_vertices + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    key_sorted = key[order]
    unique, start, counts = np.unique(key_sorted, return_index=True, return_counts=True)
    if np.any(counts > 2):
        raise ValueError(f"{int(np.sum(counts > 2))} edges are shared by more than two faces")
    first = order[start]
    second = np.where(counts == 2, order[np.minimum(start + 1, len(order) - 1)], -1)
    if np.any(second >= 0):
        both = second >= 0
        if np.any(a[first[both]] == a[second[both]]):
            raise ValueError("two faces use an edge in the same direction (inconsistent winding)")
    edges = np.column_stack([unique // n_vertices, unique % n_vertices])
    hinge = np.column_stack(
        [a[first], b[first], c[first], np.where(second >= 0, c[np.maximum(second, 0)], -1)]
    )
    edges_faces = np.column_stack([f[first], np.where(second >= 0, f[np.maximum(second, 0)], -1)])
    boundary_vertex = np.zeros(n_vertices, dtype=bool)
    boundary_vertex[edges[counts == 1].reshape(-1)] = True
    return Topology(
        faces=faces,
        edges=edges.astype(np.int64),
        edges_faces=edges_faces.astype(np.int64),
        hinge=hinge.astype(np.int64),
        boundary_vertex=boundary_vertex,
    )


def boundary_loops(topo: Topology) -> list[IntArray]:
    """Boundary loops of an oriented mesh, each in the faces' winding direction.

    Parameters
    ----------
    topo
        Mesh topology.

    Returns
    -------
    loops : list of (k,) int
        Vertex indices of each closed boundary loop; raises ``ValueError`` when a
        boundary vertex has more than one outgoing boundary edge (a pinched vertex).
    """
    boundary = topo.edges_faces[:, 1] < 0
    start = topo.hinge[boundary, 0]
    end = topo.hinge[boundary, 1]
    if len(np.unique(start)) != len(start):
        raise ValueError("a boundary vertex is shared by two boundary loops (pinched vertex)")
    following = dict(zip(start.tolist(), end.tolist(), strict=True))
    loops: list[IntArray] = []
    seen: set[int] = set()
    for s in start.tolist():
        if s in seen:
            continue
        loop = [s]
        seen.add(s)
        nxt = following[s]
        while nxt != s:
            if nxt in seen or nxt not in following:
                raise ValueError("boundary edges do not form closed loops")
            loop.append(nxt)
            seen.add(nxt)
            nxt = following[nxt]
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def face_components(topo: Topology) -> IntArray:
    """Connected-component label of every face (faces joined across shared edges).

    Returns
    -------
    labels : (m,) int
        Component index per face, numbered from 0.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = len(topo.faces)
    pair = topo.edges_faces[topo.interior_edge]
    graph = coo_matrix((np.ones(len(pair)), (pair[:, 0], pair[:, 1])), shape=(m, m))
    _, labels = connected_components(graph, directed=False)
    return np.asarray(labels, dtype=np.int64)


def face_normals(vertices: ArrayLike, faces: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Unit normals and areas of triangles.

    Parameters
    ----------
    vertices : (n, 3) float
        Positions in mm.
    faces : (m, 3) int
        Vertex indices, counter-clockwise.

    Returns
    -------
    normals : (m, 3) float
        Unit normals (zero for degenerate faces).
    areas : (m,) float
        Areas in mm².
    """
    vertices = np.asanyarray(vertices, dtype=np.float64)
    faces = np.asanyarray(faces, dtype=np.int64)
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    normals = cross / np.where(norm > 0, norm, 1.0)[:, None]
    return normals, 0.5 * norm


def vertex_normals(vertices: ArrayLike, faces: ArrayLike) -> FloatArray:
    """Area-weighted unit vertex normals.

    Returns
    -------
    normals : (n, 3) float
    """
    vertices = np.asanyarray(vertices, dtype=np.float64)
    faces = np.asanyarray(faces, dtype=np.int64)
    fn, area = face_normals(vertices, faces)
    acc = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(acc, faces[:, k], fn * area[:, None])
    norm = np.linalg.norm(acc, axis=1)
    return np.asarray(acc / np.where(norm > 0, norm, 1.0)[:, None])


def corner_angles(
    vertices: ArrayLike, faces: ArrayLike, gradient: bool = False
) -> tuple[FloatArray, FloatArray | None]:
    """Interior angle at every face corner, optionally with its gradient.

    Parameters
    ----------
    vertices : (n, 3) float
        Positions.
    faces : (m, 3) int
        Vertex indices.
    gradient
        Also return the derivatives.

    Returns
    -------
    angles : (m, 3) float
        Angle (rad) at corner ``k`` of each face, between the edges to the next and the
        previous corner.
    grad : (m, 3, 3, 3) float or None
        ``grad[f, k, j]`` is the derivative of ``angles[f, k]`` with respect to the
        position of corner ``(k + j) % 3`` of face ``f`` (j = 0: the corner itself,
        1: next, 2: previous).
    """
    vertices = np.asanyarray(vertices, dtype=np.float64)
    faces = np.asanyarray(faces, dtype=np.int64)
    tri = vertices[faces]  # (m, 3, 3)
    centre = tri
    nxt = np.roll(tri, -1, axis=1)
    prv = np.roll(tri, -2, axis=1)
    a = nxt - centre
    b = prv - centre
    cross = np.cross(a, b)
    sin = np.linalg.norm(cross, axis=2)
    cos = np.einsum("ijk,ijk->ij", a, b)
    angles = np.arctan2(sin, cos)
    if not gradient:
        return angles, None
    n_hat = cross / np.where(sin > tol.zero, sin, 1.0)[..., None]
    aa = np.einsum("ijk,ijk->ij", a, a)
    bb = np.einsum("ijk,ijk->ij", b, b)
    # the angle closes when a turns towards b and opens when b turns away from a
    d_next = -np.cross(n_hat, a) / aa[..., None]
    d_prev = np.cross(n_hat, b) / bb[..., None]
    grad = np.zeros((len(faces), 3, 3, 3))
    grad[:, :, 0] = -(d_next + d_prev)
    grad[:, :, 1] = d_next
    grad[:, :, 2] = d_prev
    return angles, grad


def fold_angles(
    vertices: ArrayLike, hinge: ArrayLike, gradient: bool = False
) -> tuple[FloatArray, FloatArray | None]:
    """Signed fold angle of interior edges, optionally with its gradient.

    Parameters
    ----------
    vertices : (n, 3) float
        Positions.
    hinge : (e, 4) int
        ``(u, v, p, q)`` per edge as in :class:`Topology` (all four valid).
    gradient
        Also return the derivatives.

    Returns
    -------
    theta : (e,) float
        Fold angle in (-pi, pi]: positive valley, negative mountain, 0 flat.
    grad : (e, 4, 3) float or None
        Derivative with respect to the positions of ``u, v, p, q``.
    """
    vertices = np.asanyarray(vertices, dtype=np.float64)
    hinge = np.asanyarray(hinge, dtype=np.int64)
    u, v, p, q = (vertices[hinge[:, k]] for k in range(4))
    e = v - u
    n_p = np.cross(e, p - u)  # normal of the face (u, v, p)
    n_q = np.cross(q - v, e)  # normal of the face (v, u, q)
    len_e = np.linalg.norm(e, axis=1)
    area_p = np.linalg.norm(n_p, axis=1)
    area_q = np.linalg.norm(n_q, axis=1)
    m_p = n_p / area_p[:, None]
    m_q = n_q / area_q[:, None]
    e_hat = e / len_e[:, None]
    sin = -np.einsum("ij,ij->i", np.cross(m_p, m_q), e_hat)
    cos = np.einsum("ij,ij->i", m_p, m_q)
    theta = np.arctan2(sin, cos)
    if not gradient:
        return theta, None
    # wing vertices move along their face normals with lever arm h = 2A/|e|
    d_p = m_p * (len_e / area_p)[:, None]
    d_q = m_q * (len_e / area_q)[:, None]
    # fractional positions of the wings' projections on the hinge, measured from u
    alpha_p = np.einsum("ij,ij->i", p - u, e) / len_e**2
    alpha_q = np.einsum("ij,ij->i", q - u, e) / len_e**2
    grad = np.zeros((len(hinge), 4, 3))
    grad[:, 0] = -(1 - alpha_p)[:, None] * d_p - (1 - alpha_q)[:, None] * d_q
    grad[:, 1] = -alpha_p[:, None] * d_p - alpha_q[:, None] * d_q
    grad[:, 2] = d_p
    grad[:, 3] = d_q
    return theta, grad


def edge_lengths(vertices: ArrayLike, edges: ArrayLike) -> FloatArray:
    """Lengths of edges.

    Parameters
    ----------
    vertices : (n, d) float
    edges : (e, 2) int

    Returns
    -------
    lengths : (e,) float
    """
    vertices = np.asanyarray(vertices, dtype=np.float64)
    edges = np.asanyarray(edges, dtype=np.int64)
    return np.asarray(np.linalg.norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], axis=1))
