"""
optimize.py
-----------

Inverse design through the forward model: move the flat crease pattern until the film's
predicted visible side lands on the target.

Variables: the crease pattern's flat vertex positions (design frame, mm) — the LCD can
only expose or not, so the bitmap stays binary and the rod width stays the design's
(≥ 2 printer pixels, checked). The film mesh follows the pattern by fixed barycentric
coordinates (:class:`.adjoint.FlatMap`): no remeshing inside the loop. The design is
rasterised and re-meshed once at the end and morphed again from flat, and that
prediction — not the loop's — is the one reported.

Objective (:mod:`.objective`): the area-weighted squared distance of the visible side
to the target after rigid registration, plus penalties on the pattern (least triangle
angle, the pattern inside the panel) and box bounds on each coordinate. Gradient by the
adjoint (:mod:`.adjoint`). Optimiser: limited-memory BFGS with the box handled by
projection and a backtracking line search that re-solves the equilibrium warm from the
last one and refuses a step whose equilibrium does not converge, is not positive
definite, or puts any star on the other side than at the start (a branch change). The
visible side is re-cast every few iterations (it is held fixed in between so that the
objective is smooth), which restarts the quasi-Newton memory.
"""

from __future__ import annotations

import logging
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmt_lab.design.pipeline import Design
from pmt_lab.morph import MorphResult, Resolution, morph_design
from pmt_lab.morph import adjoint as adj
from pmt_lab.morph.design_io import DesignInput, load_design
from pmt_lab.morph.mesh import FloatArray, IntArray
from pmt_lab.morph.objective import ShapeObjective
from pmt_lab.morph.visible import depth_buffer, visible_area

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]

#: Weight of the least-angle penalty, %² per rad² below the limit.
ANGLE_WEIGHT = 100.0
#: Weight of the panel penalty, %² per mm² outside the panel's margin.
PANEL_WEIGHT = 100.0
#: Margin kept free at the panel's edge, mm.
PANEL_MARGIN = 1.0
#: Armijo constant and most halvings of the line search.
ARMIJO = 1e-4
LINE_SEARCH_STEPS = 5
#: Halvings of a pattern step whose equilibrium Newton cannot reach directly.
PATH_DEPTH = 1
#: Neighbouring rays of the range mesh are joined unless their depths differ by more
#: than this many ray spacings (a slope of ~76°: steeper is a scanner's shadow edge).
RANGE_JUMP = 4.0
#: Printer pixels a rod must be wide at least.
MIN_ROD_PIXELS = 2.0


@dataclass
class OptimizeOptions:
    """Settings of :func:`optimize`.

    Attributes
    ----------
    iterations
        Most accepted quasi-Newton steps.
    seconds
        Wall-time budget, s (None: iterations only); the loop stops before an iteration
        that would start after it.
    resolution
        Forward-model mesh (as in :func:`pmt_lab.morph.morph_design`).
    bound_fraction
        Each pattern coordinate stays within this fraction of the mean pattern edge of
        its start.
    step_fraction
        First trust radius of a step: the largest pattern-vertex move, as a fraction of
        the mean pattern edge; doubled after a step taken whole, halved after a refused
        one (up to ``bound_fraction``).
    newton_iterations
        Newton steps a warm re-solve may take before the trial step is refused.
    min_angle_deg
        Least flat pattern angle before the penalty acts, degrees (or 0.9 × the
        pattern's own least angle, when that is smaller).
    memory
        Quasi-Newton pairs kept.
    refresh
        Iterations between re-casts of the visible side.
    verify
        Rasterise, re-mesh and morph the result from flat at the end (the reported
        prediction); False reports the loop's own prediction.
    seed_sign
        Sign of the imperfection seed (+1 toward the designed side), part of the design;
        None tries +1 and, when that film is not on the designed branch, −1, and keeps
        the seed whose film is (else the better prediction).
    linear_solver
        ``auto``, ``cholmod`` or ``superlu``.
    """

    iterations: int = 20
    seconds: float | None = None
    resolution: Resolution = 1.2
    bound_fraction: float = 0.25
    step_fraction: float = 0.05
    newton_iterations: int = 30
    min_angle_deg: float = 10.0
    memory: int = 8
    refresh: int = 5
    verify: bool = True
    seed_sign: float | None = None
    linear_solver: str = "auto"


@dataclass
class Prediction:
    """The predicted film scored on its visible side (evaluation after registration).

    Attributes
    ----------
    mean_deviation_pct, max_deviation_pct
        % of the target's bounding-box diagonal.
    star_flips, stars
        Stars on the other side than designed, and stars checked.
    branch
        ``designed`` (no flip), ``mirror`` (every star flipped) or ``mixed``.
    stability_margin
        Smallest eigenvalue of the gauged Hessian, N/mm (None: not computed).
    resolution
        Forward-model mesh, as given.
    converged
        The forward model converged.
    membrane_compressed_fraction
        Membrane area fraction whose smaller principal stretch is below 1 (in
        compression rather than tension).
    visible_fraction
        Projected area a scanner above sees over the dried film's area.
    """

    mean_deviation_pct: float
    max_deviation_pct: float
    star_flips: int
    stars: int
    branch: str
    stability_margin: float | None
    resolution: Any
    converged: bool
    membrane_compressed_fraction: float
    visible_fraction: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready copy."""
        res = self.resolution
        return {
            "mean_deviation_pct": self.mean_deviation_pct,
            "max_deviation_pct": self.max_deviation_pct,
            "star_flips": self.star_flips,
            "stars": self.stars,
            "branch": self.branch,
            "stability_margin": self.stability_margin,
            "resolution": list(res) if isinstance(res, tuple) else res,
            "converged": self.converged,
            "membrane_compressed_fraction": self.membrane_compressed_fraction,
            "visible_fraction": self.visible_fraction,
        }


@dataclass
class OptimizeResult:
    """Outcome of :func:`optimize`.

    Attributes
    ----------
    design
        The optimised design (re-assigned and re-rasterised), or the start when no step
        improved it.
    prediction
        The reported prediction (re-meshed from the bitmap when ``verify``).
    initial
        The start design's prediction.
    loop_prediction
        The loop's own prediction at its best iterate (fixed mesh).
    history
        Per iteration: ``iteration``, ``objective``, ``mean_deviation_pct``,
        ``max_deviation_pct``, ``star_flips``, ``newton_steps``, ``seconds``,
        ``line_search`` (trials).
    iterations
        Accepted steps.
    seconds
        Wall time, s.
    stopped
        Why the loop ended (``iterations``, ``time``, ``cancelled``, ``no descent``).
    variables
        Design variables (2 × pattern vertices).
    evaluation
        The evaluation of the reported prediction's visible side (registered mesh and
        per-vertex deviation: the deviation map).
    seed_sign
        The imperfection seed's sign the design is predicted with.
    """

    design: Design
    prediction: Prediction
    initial: Prediction
    loop_prediction: Prediction | None
    history: list[dict[str, Any]] = field(default_factory=list)
    iterations: int = 0
    seconds: float = 0.0
    stopped: str = "iterations"
    variables: int = 0
    evaluation: Any = field(default=None, repr=False)
    seed_sign: float = 1.0

    def optimization_dict(self) -> dict[str, Any]:
        """The ``optimization`` block of design.json and the JSON output."""
        return {
            "iterations": self.iterations,
            "seconds": self.seconds,
            "stopped": self.stopped,
            "variables": self.variables,
            "seed_sign": self.seed_sign,
            "initial": self.initial.as_dict(),
            "loop_prediction": None
            if self.loop_prediction is None
            else self.loop_prediction.as_dict(),
            "history": self.history,
        }


def branch_name(flips: int, stars: int) -> str:
    """``designed``, ``mirror`` or ``mixed`` for a star-flip count."""
    if flips == 0:
        return "designed"
    if flips == stars:
        return "mirror"
    return "mixed"


class StarSides:
    """Which side of its spoke ring each interior star apex is on (designed and now).

    Parameters
    ----------
    info
        The design folder's contents.
    flat : (n, 2) float
        Film-mesh flat positions (bitmap frame), mm.
    """

    def __init__(self, info: DesignInput, flat: FloatArray) -> None:
        from scipy.spatial import cKDTree

        tree = cKDTree(flat)
        self.rings: list[IntArray] = []
        designed = []
        for apex, ring in info.stars():
            idx = [apex, *ring]
            _, near = tree.query(info.to_bitmap_frame(info.flat[idx]))
            self.rings.append(np.asarray(near, dtype=np.int64))
            designed.append(self._side(info.folded[idx]))
        self.designed = np.asarray(designed)

    @staticmethod
    def _side(points: FloatArray) -> float:
        apex, ring = points[0], points[1:]
        nrm = np.cross(ring, np.roll(ring, -1, axis=0)).sum(axis=0)
        return float(np.sign((apex - ring.mean(axis=0)) @ nrm))

    def sides(self, x: FloatArray) -> NDArray[np.float64]:
        """Side of each star at positions ``x`` (n, 3), ±1."""
        return np.asarray([self._side(x[r]) for r in self.rings])

    def flips(self, x: FloatArray) -> int:
        """Stars on the other side than designed."""
        return int(np.sum(self.sides(x) != self.designed)) if len(self.rings) else 0


def _angles(p: NDArray[np.complex128] | FloatArray) -> NDArray[np.complex128]:
    """The three corner angles of triangles (m, 3, 2) in a complex-step-safe form."""
    out = []
    for k in range(3):
        a = p[:, (k + 1) % 3] - p[:, k]
        b = p[:, (k + 2) % 3] - p[:, k]
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        dot = a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]
        out.append(np.arctan2(cross.real, dot.real) + 1j * _atan2_imag(cross, dot))
    return np.stack(out, axis=1)


def _atan2_imag(y: Any, x: Any) -> Any:
    """Imaginary part of atan2 under the complex step: (x dy − y dx) / (x² + y²)."""
    yr, xr = np.real(y), np.real(x)
    return (xr * np.imag(y) - yr * np.imag(x)) / (xr**2 + yr**2)


def angle_penalty(
    pattern: FloatArray, faces: IntArray, limit: float
) -> tuple[float, FloatArray, float]:
    """``Σ w (limit − θ)₊²`` over the pattern's corner angles, its gradient (k, 2) and
    the least angle (radians)."""
    p = pattern[faces]
    theta = _angles(p).real
    deficit = np.maximum(limit - theta, 0.0)
    value = float(ANGLE_WEIGHT * np.sum(deficit**2))
    grad = np.zeros_like(pattern)
    if np.any(deficit > 0):
        bad = np.flatnonzero(deficit.max(axis=1) > 0)
        for corner in range(3):
            for axis in range(2):
                q = p[bad].astype(np.complex128)
                q[:, corner, axis] += 1j * adj.COMPLEX_STEP
                d_theta = _angles(q).imag / adj.COMPLEX_STEP
                g = -2.0 * ANGLE_WEIGHT * np.sum(deficit[bad] * d_theta, axis=1)
                np.add.at(grad[:, axis], faces[bad, corner], g)
    return value, grad, float(theta.min())


def panel_penalty(
    bitmap_points: FloatArray, size: tuple[float, float], linear: FloatArray
) -> tuple[float, FloatArray]:
    """Quadratic penalty on pattern vertices (bitmap frame, mm) outside the panel's
    margin, with its gradient in the design frame (k, 2)."""
    lo = np.array([PANEL_MARGIN, PANEL_MARGIN])
    hi = np.asarray(size) - PANEL_MARGIN
    below = np.minimum(bitmap_points - lo, 0.0)
    above = np.maximum(bitmap_points - hi, 0.0)
    excess = below + above
    value = float(PANEL_WEIGHT * np.sum(excess**2))
    return value, np.asarray((2.0 * PANEL_WEIGHT * excess) @ linear.T)


def _vertex_weights(model: Any, x: FloatArray) -> FloatArray:
    """The projected area a scanner sees of each triangle (its rays of the depth buffer
    × spacing²) shared onto its corners, mm², (n,): tuck walls seen edge-on weigh
    what they show, not their area."""
    faces = model.mesh.faces
    seen = visible_area(x, faces, depth_buffer(x, faces))
    w = np.repeat(seen / 3.0, 3)
    return np.asarray(
        np.bincount(faces.reshape(-1), w, minlength=len(model.mesh.vertices)), dtype=np.float64
    )


def compressed_fraction(model: Any, x: FloatArray) -> float:
    """Membrane area fraction whose smaller principal stretch is below 1."""
    lam = model.stretches(x)
    mem = ~model.mesh.rod
    if not mem.any():
        return 0.0
    p = model.mesh.vertices[model.mesh.faces]
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    bad = mem & (lam[:, 0] < 1.0)
    return float(area[bad].sum() / area[mem].sum())


def predict(
    result: MorphResult,
    target: Any,
    sides: StarSides | None = None,
    resolution: Any = None,
    stability_margin: float | None = None,
) -> tuple[Prediction, Any]:
    """Score a forward-model result on its visible side through the evaluation.

    Returns the prediction and the evaluation result (its registration pose starts the
    objective's).
    """
    import trimesh

    from pmt_lab.evaluation import evaluate

    x, faces = result.vertices, result.faces
    # what a scanner above the film returns: the depth buffer's hits as a range mesh
    buffer = depth_buffer(x, faces)
    sv, sf = buffer.range_mesh(RANGE_JUMP * buffer.step)
    ev = evaluate(trimesh.Trimesh(sv, sf, process=False), target, allow_mismatch=True)
    seen = visible_area(x, faces, buffer)
    if sides is not None:
        flips, stars = sides.flips(x), len(sides.rings)
    else:
        flips, stars = result.report.star_flips, result.report.stars
    p = x[faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    model = result.model
    compressed = compressed_fraction(model, x) if model is not None else float("nan")
    return (
        Prediction(
            mean_deviation_pct=float(ev.stats.mean_pct),
            max_deviation_pct=float(ev.stats.max_pct),
            star_flips=flips,
            stars=stars,
            branch=branch_name(flips, stars),
            stability_margin=stability_margin,
            resolution=resolution,
            converged=bool(result.report.converged),
            membrane_compressed_fraction=compressed,
            visible_fraction=float(seen.sum() / area.sum()),
        ),
        ev,
    )


class _Problem:
    """The objective in the pattern coordinates, with a warm equilibrium."""

    def __init__(
        self,
        model: Any,
        x: FloatArray,
        fmap: adj.FlatMap,
        pattern_faces: IntArray,
        objective: ShapeObjective,
        sides: StarSides,
        panel: tuple[float, float],
        centre: FloatArray,
        angle_limit: float,
        linear_solver: str,
        newton_iterations: int,
    ) -> None:
        self.model = model
        self.fmap = fmap
        self.faces = pattern_faces
        self.objective = objective
        self.sides = sides
        self.panel = panel
        self.centre = centre
        self.angle_limit = angle_limit
        self.edges = adj.fibre_edges(model)
        self.solver = adj.EquilibriumSolver(
            model, max_iterations=newton_iterations, linear_solver=linear_solver
        )
        self.x = x
        self.start_sides = sides.sides(x)
        self.equilibrium: adj.Equilibrium | None = None

    def equilibrium_at(
        self, pattern: FloatArray, x0: FloatArray, start: FloatArray | None, depth: int = 0
    ) -> adj.Equilibrium | None:
        """The equilibrium at ``pattern``, warm from ``x0`` (the equilibrium at
        ``start``); when Newton does not converge in its budget, the step is followed
        through its midpoint (up to :data:`PATH_DEPTH` halvings). None when that fails
        or a star changes side."""
        adj.set_flat(self.model, self.fmap.flat(pattern), self.edges)
        eq = self.solver.solve(x0)
        if not eq.converged:
            if start is None or depth >= PATH_DEPTH:
                logger.info("optimiser: equilibrium not converged (residual %.2e N)", eq.residual)
                return None
            middle = 0.5 * (start + pattern)
            half = self.equilibrium_at(middle, x0, start, depth + 1)
            if half is None:
                return None
            return self.equilibrium_at(pattern, half.x, middle, depth + 1)
        sides = self.sides.sides(eq.x)
        if not np.array_equal(sides, self.start_sides):
            logger.info("optimiser: %d stars changed side", int(np.sum(sides != self.start_sides)))
            return None
        return eq

    def evaluate(
        self, pattern: FloatArray, x0: FloatArray, start: FloatArray | None = None
    ) -> tuple[float, FloatArray, dict[str, Any]] | None:
        """Objective, gradient (k, 2) and numbers at ``pattern`` (the equilibrium warm
        from ``x0``, the one at ``start``); None when the equilibrium does not converge
        or changes branch."""
        found = self.equilibrium_at(pattern, x0, start)
        if found is None:
            return None
        eq = found  # the path ends at `pattern`: the model's flat positions are its
        val = self.objective(eq.x)
        lam = self.solver.adjoint(eq, val.gradient)
        d_flat = -adj.mixed_product(self.model, eq.x, lam, self.edges)
        grad = self.fmap.pull_back(d_flat)
        a_val, a_grad, least = angle_penalty(pattern, self.faces, self.angle_limit)
        bitmap = self.centre + (pattern - self.fmap.pattern0) @ self.fmap.linear
        p_val, p_grad = panel_penalty(bitmap, self.panel, self.fmap.linear)
        info = {
            "objective": val.value,
            "penalty": a_val + p_val,
            "mean_deviation_pct": val.mean_pct,
            "max_deviation_pct": val.max_pct,
            "star_flips": self.sides.flips(eq.x),
            "newton_steps": eq.iterations,
            "least_angle_deg": float(np.degrees(least)),
        }
        self.equilibrium = eq
        return val.value + a_val + p_val, grad + a_grad + p_grad, info


def _two_loop(grad: FloatArray, pairs: list[tuple[FloatArray, FloatArray]], gamma: float) -> Any:
    q = grad.copy()
    alphas = []
    for s, y in reversed(pairs):
        rho = 1.0 / float(y @ s)
        a = rho * float(s @ q)
        alphas.append(a)
        q -= a * y
    r = gamma * q
    for (s, y), a in zip(pairs, reversed(alphas), strict=True):
        rho = 1.0 / float(y @ s)
        b = rho * float(y @ r)
        r += s * (a - b)
    return r


def optimize(
    design: Design,
    options: OptimizeOptions | None = None,
    *,
    target: Any = None,
    progress: Progress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> OptimizeResult:
    """Optimise a design's flat pattern so that its predicted film meets the target.

    Parameters
    ----------
    design
        A finished design (in memory).
    options
        Budget and settings.
    target
        The surface to land on (``trimesh.Trimesh``, mm); default: the design's target.
    progress
        Called with one line per iteration.
    should_stop
        Polled between iterations and line-search trials; True ends the loop with the
        best design so far (as does ``KeyboardInterrupt``).

    Returns
    -------
    result
        The best design, its prediction and the history.
    """
    from pmt_lab.design.exports import write_all
    from pmt_lab.morph import design_target
    from pmt_lab.morph.correct import corrected_design

    opts = options or OptimizeOptions()
    say = progress or (lambda message: None)
    began = time.perf_counter()
    rod_px = design.parameters.rod_width / design.grid.pitch
    if rod_px < MIN_ROD_PIXELS:
        logger.warning("rod width %.2f px is below %g printer pixels", rod_px, MIN_ROD_PIXELS)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "start"
        write_all(design, folder)
        info = load_design(folder)
        if target is None:
            target = design_target(info.report)
        if target is None:
            from pmt_lab.errors import BadInputError

            raise BadInputError("optimisation needs a target surface (built-in or given)")
        signs = [opts.seed_sign] if opts.seed_sign is not None else [1.0, -1.0]
        tried: list[tuple[float, MorphResult, StarSides, Prediction, Any]] = []
        for sign in signs:
            say(f"forward model of the start design (continuation from flat, seed {sign:+.0f})")
            start = morph_design(folder, resolution=opts.resolution, seed_sign=sign)
            assert start.model is not None
            sides = StarSides(info, start.model.mesh.vertices)
            pred, ev = predict(start, target, sides, opts.resolution)
            tried.append((sign, start, sides, pred, ev))
            if pred.branch == "designed" and pred.converged:
                break
            say(f"seed {sign:+.0f}: branch {pred.branch} ({pred.star_flips}/{pred.stars} flips)")
    # the designed branch if a seed reaches it, else the better converged prediction
    seed_sign, start, sides, initial, ev = min(
        tried,
        key=lambda t: (t[3].branch != "designed", not t[3].converged, t[3].mean_deviation_pct),
    )
    model = start.model
    assert model is not None
    start_evaluation = ev
    say(
        f"start: mean {initial.mean_deviation_pct:.2f} %, max {initial.max_deviation_pct:.2f} % "
        f"(visible side), {initial.star_flips}/{initial.stars} flips, branch {initial.branch}"
    )
    # the design frame -> bitmap frame map (affine, the start's placement kept)
    p0 = np.asarray(design.flat.vertices, dtype=np.float64)
    origin = info.to_bitmap_frame(np.zeros((1, 2)))[0]
    linear = np.vstack(
        [
            info.to_bitmap_frame(np.array([[1.0, 0.0]]))[0] - origin,
            info.to_bitmap_frame(np.array([[0.0, 1.0]]))[0] - origin,
        ]
    )
    centre = info.to_bitmap_frame(p0)
    weights = adj.barycentric_map(model.mesh.vertices, centre, info.faces)
    fmap = adj.FlatMap(model.mesh.vertices.copy(), p0, linear, weights)
    x = np.asarray(start.vertices, dtype=np.float64)
    objective = ShapeObjective(
        np.asarray(target.vertices),
        np.asarray(target.faces),
        _vertex_weights(model, x),
        ev.registration.pose,
    )
    edges_cp = info.edges
    mean_edge = float(np.mean(np.linalg.norm(p0[edges_cp[:, 0]] - p0[edges_cp[:, 1]], axis=1)))
    delta = opts.bound_fraction * mean_edge
    lo, hi = p0 - delta, p0 + delta
    _, _, least0 = angle_penalty(p0, info.faces, 0.0)
    limit = min(np.radians(opts.min_angle_deg), 0.9 * least0)
    problem = _Problem(
        model,
        x,
        fmap,
        info.faces,
        objective,
        sides,
        design.grid.size,
        centre,
        limit,
        opts.linear_solver,
        opts.newton_iterations,
    )
    radius = opts.step_fraction * mean_edge
    first = problem.evaluate(p0, x)
    if first is None:
        raise_failed = "the start design's equilibrium did not re-converge"
        from pmt_lab.errors import WorkFailedError

        raise WorkFailedError(f"optimisation: {raise_failed}")
    f, g, numbers = first
    assert problem.equilibrium is not None
    x = problem.equilibrium.x
    history: list[dict[str, Any]] = [
        {"iteration": 0, **numbers, "seconds": time.perf_counter() - began, "line_search": 0}
    ]
    say(_line(history[-1]))
    p = p0.copy()
    best = (f, p.copy(), x.copy(), numbers)
    pairs: list[tuple[FloatArray, FloatArray]] = []
    stopped = "iterations"
    accepted = 0
    try:
        for it in range(1, opts.iterations + 1):
            if should_stop is not None and should_stop():
                stopped = "cancelled"
                break
            elapsed = time.perf_counter() - began
            if opts.seconds is not None and elapsed >= opts.seconds:
                stopped = "time"
                break
            if it > 1 and opts.refresh > 0 and (it - 1) % opts.refresh == 0:
                # a new visible side: a new (smooth) objective, the memory restarts
                objective.set_weights(_vertex_weights(model, x))
                again = problem.evaluate(p, x)
                if again is None:
                    stopped = "no descent"
                    break
                f, g, numbers = again
                pairs = []
                if f < best[0]:
                    best = (f, p.copy(), x.copy(), numbers)
            gv = g.reshape(-1)
            # projected gradient: coordinates at a bound that the gradient pushes out stay
            pv, lov, hiv = p.reshape(-1), lo.reshape(-1), hi.reshape(-1)
            free = ~(((pv <= lov) & (gv > 0)) | ((pv >= hiv) & (gv < 0)))
            if pairs:
                s, y = pairs[-1]
                gamma = float(s @ y) / float(y @ y)
            else:
                gamma = 0.05 * delta / max(float(np.abs(gv).max()), 1e-300)
            d = -_two_loop(np.where(free, gv, 0.0), pairs, gamma)
            d[~free] = 0.0
            if float(d @ gv) >= 0.0:
                pairs = []
                d = -gamma * np.where(free, gv, 0.0)
            # trust region: no pattern vertex moves more than `radius` in one step
            longest = float(np.linalg.norm(d.reshape(-1, 2), axis=1).max())
            alpha = min(1.0, radius / longest) if longest > 0 else 1.0
            trial = None
            tries = 0
            for _trial in range(LINE_SEARCH_STEPS):
                if should_stop is not None and should_stop():
                    break
                tries += 1
                cand = np.clip(pv + alpha * d, lov, hiv).reshape(p.shape)
                got = problem.evaluate(cand, x, p)
                if got is not None and got[0] <= f + ARMIJO * float(gv @ (cand.reshape(-1) - pv)):
                    trial = (cand, got)
                    break
                alpha *= 0.5
            radius = radius * 2.0 if tries == 1 else radius * 0.5 ** (tries - 1)
            radius = min(radius, delta)
            if trial is None:
                if should_stop is not None and should_stop():
                    stopped = "cancelled"
                    break
                if pairs:
                    pairs = []
                    continue
                stopped = "no descent"
                break
            cand, (f_new, g_new, numbers) = trial
            assert problem.equilibrium is not None
            x = problem.equilibrium.x
            s_vec = (cand - p).reshape(-1)
            y_vec = (g_new - g).reshape(-1)
            if float(s_vec @ y_vec) > 1e-12 * float(np.linalg.norm(s_vec) * np.linalg.norm(y_vec)):
                pairs.append((s_vec, y_vec))
                pairs = pairs[-opts.memory :]
            p, f, g = cand, f_new, g_new
            accepted += 1
            history.append(
                {
                    "iteration": it,
                    **numbers,
                    "seconds": time.perf_counter() - began,
                    "line_search": tries,
                }
            )
            say(_line(history[-1]))
            if f < best[0]:
                best = (f, p.copy(), x.copy(), numbers)
    except KeyboardInterrupt:
        stopped = "cancelled"
        say("interrupted: keeping the best design so far")
    _, p_best, x_best, _ = best
    # the loop's own prediction at the best iterate (fixed mesh)
    adj.set_flat(model, fmap.flat(p_best), problem.edges)
    eq = problem.solver.solve(x_best)
    margin = problem.solver.stability_margin(eq)
    loop_result = MorphResult(
        eq.x - eq.x.mean(axis=0),
        model.mesh.faces,
        model.mesh.vertices,
        model.mesh.rod,
        start.report,
        model,
    )
    loop_prediction, evaluation = predict(loop_result, target, sides, opts.resolution, margin)
    loop_prediction.converged = eq.converged
    changed = accepted > 0 and not np.array_equal(p_best, p0)
    out_design = corrected_design(design, p_best) if changed else design
    prediction = loop_prediction
    if not changed:
        # the start design is what was morphed from its own bitmap at the start
        prediction = replace(initial, stability_margin=margin)
        evaluation = start_evaluation
    elif opts.verify:
        say("checking: rasterised, re-meshed and morphed from flat")
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "result"
            write_all(out_design, folder)
            check_info = load_design(folder)
            signs = [seed_sign] if opts.seed_sign is not None else [seed_sign, -seed_sign]
            checks: list[tuple[float, MorphResult, StarSides]] = []
            for sign in signs:
                check = morph_design(folder, resolution=opts.resolution, seed_sign=sign)
                check_sides = StarSides(check_info, check.flat)
                checks.append((sign, check, check_sides))
                same = check_sides.flips(np.asarray(check.vertices)) == loop_prediction.star_flips
                if same and check.report.converged:
                    break
                say(
                    f"the re-meshed design took another branch with seed {sign:+.0f}"
                    + (": trying the other seed" if len(checks) < len(signs) else "")
                )
        # the check on the loop's branch when a seed reaches it (else the first)
        seed_sign, check, check_sides = min(
            checks,
            key=lambda c: (
                not c[1].report.converged,
                c[2].flips(np.asarray(c[1].vertices)) != loop_prediction.star_flips,
            ),
        )
        if not check.report.converged:
            logger.warning("the re-meshed design's forward model did not converge")
        cm = check.model
        check_margin = None
        if cm is not None and check.report.converged:
            solver = adj.EquilibriumSolver(cm, linear_solver=opts.linear_solver)
            check_eq = solver.solve(np.asarray(check.vertices))
            check_margin = solver.stability_margin(check_eq)
        prediction, evaluation = predict(check, target, check_sides, opts.resolution, check_margin)
    seconds = time.perf_counter() - began
    say(
        f"result: mean {prediction.mean_deviation_pct:.2f} %, max "
        f"{prediction.max_deviation_pct:.2f} % (visible side), {prediction.star_flips} flips, "
        f"branch {prediction.branch}, stability margin {prediction.stability_margin or 0:.3g} "
        f"N/mm, {seconds:.0f} s"
        + ("" if prediction.converged else " — the forward model did NOT converge: no prediction")
    )
    return OptimizeResult(
        design=out_design,
        prediction=prediction,
        initial=initial,
        loop_prediction=loop_prediction,
        history=history,
        iterations=accepted,
        seconds=seconds,
        stopped=stopped,
        variables=p0.size,
        evaluation=evaluation,
        seed_sign=seed_sign,
    )


def _line(row: dict[str, Any]) -> str:
    return (
        f"iteration {row['iteration']}: objective {row['objective']:.4g}, mean "
        f"{row['mean_deviation_pct']:.2f} %, max {row['max_deviation_pct']:.2f} %, "
        f"{row['star_flips']} flips, {row['seconds']:.1f} s"
    )
