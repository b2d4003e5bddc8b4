"""
objective.py
------------

The inverse design's objective: how far the visible side of a dried film lies from its
target, after the rigid registration the evaluation does, kept inside the objective.

    J(x) = 10⁴ Σ_i a_i |y_i − c(y_i)|² / (Σ_i a_i · D²),   y_i = R x_i + t,

over the visible vertices ``i`` (:mod:`.visible`) with fixed area weights ``a_i``,
``c`` the closest point on the target and ``D`` the target's bounding-box diagonal, so
``√J`` is the area-weighted RMS deviation in % of the diagonal (the unit of the
evaluation's mean and max). ``(R, t)`` minimises ``J`` (Gauss–Newton on the point-to-
plane residuals, warm-started from the last pose); at that minimum the pose is
stationary, so ``∂J/∂x_i = 2·10⁴ a_i Rᵀ (y_i − c_i) / (Σ a · D²)`` needs no derivative
of the pose (envelope theorem) nor of the closest point (``|y − c(y)|²`` has gradient
``2 (y − c)``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pmt_lab.evaluation.closest import TriangleIndex
from pmt_lab.evaluation.registration import Pose
from pmt_lab.morph.mesh import FloatArray

logger = logging.getLogger(__name__)

#: Gauss–Newton steps of the registration, and the pose change that ends it (mm).
REGISTRATION_STEPS = 100
REGISTRATION_TOLERANCE = 1e-10


def _rotation(w: FloatArray) -> FloatArray:
    """Rotation matrix of a rotation vector (Rodrigues), (3, 3)."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-300:
        return np.eye(3)
    k = w / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * kx @ kx)


@dataclass
class ObjectiveValue:
    """One evaluation of the objective.

    Attributes
    ----------
    value
        ``J``, %² (of the target diagonal).
    gradient : (n, 3) float
        ``∂J/∂x``, %²/mm (zero off the visible side).
    mean_pct, max_pct
        Mean and largest distance of the visible vertices from the target, % of the
        diagonal (unweighted, as the evaluation reports a scan's).
    pose
        The registration ``x -> R x + t``.
    """

    value: float
    gradient: FloatArray
    mean_pct: float
    max_pct: float
    pose: Pose


class ShapeObjective:
    """``J`` for one target and one set of visible vertices with their weights.

    Parameters
    ----------
    target_vertices : (v, 3) float
    target_faces : (f, 3) int
        The target surface, mm.
    weights : (n,) float
        Area weight ``a_i`` of each film vertex, mm² (0: not scored).
    pose
        Start of the registration (e.g. the evaluation's).
    diagonal
        Normalising length ``D``, mm (default: the target's bounding-box diagonal).
    """

    def __init__(
        self,
        target_vertices: FloatArray,
        target_faces: NDArray[np.int64],
        weights: FloatArray,
        pose: Pose,
        diagonal: float | None = None,
    ) -> None:
        tv = np.asarray(target_vertices, dtype=np.float64)
        self.index = TriangleIndex(tv, np.asarray(target_faces, dtype=np.int64), workers=1)
        self.diagonal = (
            float(np.linalg.norm(np.ptp(tv, axis=0))) if diagonal is None else float(diagonal)
        )
        self.set_weights(weights)
        self.pose = pose

    def set_weights(self, weights: FloatArray) -> None:
        """New area weights (n,), mm² (a new visible side)."""
        w = np.asarray(weights, dtype=np.float64)
        self.weights = w
        self.scored = np.flatnonzero(w > 0)
        self.scale = 1e4 / (float(w.sum()) * self.diagonal**2)

    def register(self, x: FloatArray) -> tuple[Pose, FloatArray, FloatArray]:
        """The pose minimising ``J`` from the last one, with the moved scored points
        and their closest points ((k, 3) each).

        Levenberg–Marquardt steps on the six pose parameters with the exact gradient
        of ``Σ a |y − c(y)|²`` (``2 a (y − c)`` per point) and the point-to-plane
        Gauss–Newton matrix; it ends when a step moves no point more than
        :data:`REGISTRATION_TOLERANCE` or no longer lowers ``J``.
        """
        p = x[self.scored]
        w = self.weights[self.scored]
        rot, trans = self.pose.rotation, self.pose.translation

        def score(r_: FloatArray, t_: FloatArray) -> tuple[float, FloatArray, FloatArray]:
            y_ = p @ r_.T + t_
            c_ = self.index.query(y_).points
            d_ = y_ - c_
            return float(np.sum(w * np.einsum("ij,ij->i", d_, d_))), y_, c_

        value, y, closest = score(rot, trans)
        damping = 1e-6
        for _ in range(REGISTRATION_STEPS):
            r = y - closest
            dist = np.linalg.norm(r, axis=1)
            normal = r / np.maximum(dist, 1e-12)[:, None]
            centre = np.average(y, axis=0, weights=w)
            arm = y - centre
            # y moves by δω × (y − ȳ) + δt
            grad = 2.0 * np.concatenate([np.cross(arm, r).T @ w, r.T @ w])
            jac = np.hstack([np.cross(arm, normal), normal])
            lhs = 2.0 * (jac * w[:, None]).T @ jac
            scale = np.diag(lhs) + 1e-12 * np.trace(lhs)
            reach = float(np.abs(arm).max())
            improved = False
            for _try in range(20):
                # Levenberg–Marquardt: a target that is a sphere makes the point-to-plane
                # matrix nearly singular along rotations about its centre
                step = -np.linalg.solve(lhs + damping * np.diag(scale), grad)
                d_rot = _rotation(step[:3])
                r_new = d_rot @ rot
                t_new = d_rot @ (trans - centre) + centre + step[3:]
                v_new, y_new, c_new = score(r_new, t_new)
                if v_new <= value:
                    improved = True
                    damping = max(damping / 10.0, 1e-9)
                    break
                damping *= 10.0
            if not improved:
                break
            move = float(np.linalg.norm(step[:3]) * reach + np.linalg.norm(step[3:]))
            converged = value - v_new <= 1e-15 * value
            rot, trans, value, y, closest = r_new, t_new, v_new, y_new, c_new
            if move < REGISTRATION_TOLERANCE or converged:
                break
        self.pose = Pose(rot, trans)
        return self.pose, y, closest

    def __call__(self, x: FloatArray) -> ObjectiveValue:
        """``J``, its gradient and the deviation numbers at positions ``x`` (n, 3), mm."""
        pose, y, closest = self.register(np.asarray(x, dtype=np.float64))
        r = y - closest
        w = self.weights[self.scored]
        d2 = np.einsum("ij,ij->i", r, r)
        value = float(self.scale * np.sum(w * d2))
        grad = np.zeros((len(x), 3))
        grad[self.scored] = 2.0 * self.scale * (w[:, None] * r) @ pose.rotation
        dist = 100.0 * np.sqrt(d2) / self.diagonal
        return ObjectiveValue(value, grad, float(dist.mean()), float(dist.max()), pose)
