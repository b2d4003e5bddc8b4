"""
remedies.py
-----------

A design that does not come out at first is tried again with the documented remedies
before the user is told what to change.

Order (each only where it applies; every attempt gets a progress line and its reason):

1. the pipeline's own apex-offset search (boundary tucks held, then free);
2. **raise the shrink** to :data:`REMEDY_SHRINK` (wider gaps: shallower stars reach 2π,
   less material, fewer collapsed tuck triangles);
3. **a coarser cell** (imported targets: resampled at :data:`COARSER` times the cell size,
   up to twice; built-ins: one ring fewer): fewer, larger stars over the same curvature.

A pattern that does not fit the printer's panel is tried again aiming at less tuck
material (:data:`SMALLER_FILLS` of the budget) before the user is asked for a smaller
target.

A fixed ``--apex-offset`` is the user's choice and is not searched; a bad-input error
(size, panel) is never retried. When nothing works the error lists every attempt, the
stars that failed and the options that would change the outcome.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace

from pmt_lab.design.pipeline import Design, DesignParameters, design
from pmt_lab.design.resample import DEFAULT_CELL_SIZE_MM, resample_target
from pmt_lab.design.targets import BUILTIN_TARGETS, Target, builtin_target
from pmt_lab.errors import BadInputError, WorkFailedError

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]

#: Shrink the second attempt uses (the largest the construction accepts is < 0.5).
REMEDY_SHRINK = 0.49
#: Cell size factor of each coarser attempt.
COARSER = 1.3
#: Coarser attempts at most.
MAX_COARSER = 2
#: Budget fills tried when the pattern does not fit the panel.
SMALLER_FILLS = (0.9, 0.8)


def design_with_remedies(
    target: Target,
    params: DesignParameters,
    progress: Progress | None = None,
    source: Target | None = None,
) -> Design:
    """:func:`~pmt_lab.design.pipeline.design`, retried with the documented remedies.

    Parameters
    ----------
    target
        The target to design (resampled, for an import).
    params
        Design parameters; ``apex_offset`` set means no offset search and no shrink
        remedy (the user fixed the geometry).
    progress
        Called with one-line progress messages.
    source
        The imported target before resampling (enables the coarser-cell remedy); ``None``
        for built-ins (their coarser cell is one ring fewer).

    Returns
    -------
    design
        The first valid design; ``design.remedies`` lists what was changed to get it.
        Raises :class:`WorkFailedError` with every attempt and what to change.
    """
    say = progress or (lambda message: None)
    attempts: list[str] = []
    tried: list[tuple[Target, DesignParameters, str]] = [(target, params, "as asked")]
    shrinks = [params.shrink]
    if params.apex_offset is None and params.shrink < REMEDY_SHRINK:
        shrinks.append(REMEDY_SHRINK)
    queue: list[tuple[Target, DesignParameters, str]] = []
    if len(shrinks) > 1:
        queue.append((target, replace(params, shrink=REMEDY_SHRINK), f"shrink {REMEDY_SHRINK}"))
    for coarse, label in _coarser_targets(target, source):
        queue.append((coarse, replace(params, shrink=shrinks[-1]), label))
    pending = tried + queue
    last: WorkFailedError | None = None
    for i, (candidate, p, label) in enumerate(pending):
        if i:
            say(f"remedy {i}: {label} (before: {attempts[-1]})")
        try:
            result = _fitting(candidate, p, say)
        except WorkFailedError as exc:
            last = exc
            attempts.append(f"{label}: {exc}")
            logger.info("design attempt %s failed: %s", label, exc)
            continue
        result.remedies = ([label] if i else []) + result.remedies
        if i:
            say(f"designed with remedy: {label}")
        return result
    assert last is not None
    raise WorkFailedError(_advice(target, params, attempts, source)) from last


def _fitting(target: Target, params: DesignParameters, say: Progress) -> Design:
    """Design; if the pattern is too large for the panel, aim at less material."""
    fills = [params.budget_fill] + [
        f for f in SMALLER_FILLS if f < params.budget_fill and params.apex_offset is None
    ]
    for k, fill in enumerate(fills):
        try:
            result = design(target, replace(params, budget_fill=fill), say)
        except BadInputError as exc:
            if "does not fit" not in str(exc) or k == len(fills) - 1:
                raise
            say(f"pattern too large for the panel: aiming at less material (fill {fills[k + 1]})")
            continue
        if k:
            result.remedies.append(f"budget fill {fill}")
        return result
    raise AssertionError("unreachable")


def _coarser_targets(target: Target, source: Target | None) -> list[tuple[Target, str]]:
    """Coarser versions of the target to try (cell size up, or one ring fewer)."""
    out: list[tuple[Target, str]] = []
    if source is not None:
        cell = float(target.parameters.get("cell_size", DEFAULT_CELL_SIZE_MM))
        for k in range(1, MAX_COARSER + 1):
            size = cell * COARSER**k
            try:
                coarse = resample_target(source, cell_size=size)
            except Exception as exc:  # a cell too coarse for the outline: stop here
                logger.info("no coarser resampling at %.2f mm: %s", size, exc)
                break
            out.append((coarse, f"coarser cells of {size:.2f} mm ({len(coarse.faces)} cells)"))
    elif target.name in BUILTIN_TARGETS:
        rings = int(target.parameters.get("rings", 0))
        if rings > 2:
            kwargs = {k: v for k, v in target.parameters.items() if k != "rings"}
            coarse = builtin_target(target.name, rings=rings - 1, **kwargs)  # type: ignore[arg-type]
            out.append((coarse, f"coarser cells: {rings - 1} rings"))
    return out


def _advice(
    target: Target, params: DesignParameters, attempts: list[str], source: Target | None
) -> str:
    """The final message: what was tried and what the user can change."""
    tried = "; ".join(f"[{a}]" for a in attempts)
    hints = []
    if source is not None:
        cell = float(target.parameters.get("cell_size", DEFAULT_CELL_SIZE_MM))
        hints.append(
            f"a coarser cell (--cell-size {cell * COARSER ** (MAX_COARSER + 1):.1f} or more)"
        )
        hints.append(
            "a smoother or smaller target patch (the stars named above are where it fails)"
        )
    else:
        hints.append("fewer rings (--rings) or a gentler target")
    if params.apex_offset is None:
        hints.append(
            "--apex-offset A (0.35–0.8) to design at one depth even beyond the budget "
            "(design.json then says budget_ok false)"
        )
    else:
        hints.append("another --apex-offset, or none (searched)")
    if params.perimeter == "full":
        hints.append("--perimeter none or partial")
    return (
        f"no valid design for {target.name} after {len(attempts)} attempts: {tried}. "
        f"What to change: {'; or '.join(hints)}"
    )
