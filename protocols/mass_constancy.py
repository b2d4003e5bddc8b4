"""Deciding when a swelling film has reached constant mass.

The paper immerses the film for at least 12 h and until equilibrium swelling is confirmed
by constant mass. Here a series of blot-and-weigh readings is *constant* when the
relative change between consecutive weighings stays below ``epsilon`` for ``consecutive``
weighings in a row **and** at least ``min_time`` has passed since immersion. Past
``max_time`` the decision goes to the operator.

Pure logic: no clock, no devices, no database.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class Verdict:
    """The state of a mass-constancy check after the latest weighing."""

    state: Literal["swelling", "constant", "overdue"]
    relative_changes: tuple[float, ...]
    """Relative change of each weighing from the one before (first: none)."""
    elapsed: float
    """Time since immersion at the latest weighing, s."""
    reason: str


@dataclass(frozen=True)
class MassConstancy:
    """Mass-constancy criterion.

    Parameters
    ----------
    epsilon
        Largest relative change counted as constant (0.005 = 0.5 %).
    consecutive
        Number of consecutive weighings whose change must stay below ``epsilon``.
    min_time
        Shortest immersion, s (12 h in the paper).
    max_time
        Immersion after which the operator decides, s.
    """

    epsilon: float = 0.005
    consecutive: int = 2
    min_time: float = 12 * 3600.0
    max_time: float = 48 * 3600.0

    def evaluate(self, weighings: Sequence[tuple[float, float]], immersed_at: float) -> Verdict:
        """Judge weighings ``[(time s, mass g), …]`` in time order.

        Raises
        ------
        ValueError
            A mass is not positive or times go backwards.
        """
        times = [t for t, _ in weighings]
        masses = [m for _, m in weighings]
        if any(m <= 0 for m in masses):
            raise ValueError(f"masses must be positive, got {masses}")
        if any(b < a for a, b in zip(times, times[1:], strict=False)):
            raise ValueError("weighings are not in time order")
        changes = tuple(abs(b - a) / a for a, b in zip(masses, masses[1:], strict=False))
        elapsed = (times[-1] - immersed_at) if times else 0.0
        recent = changes[-self.consecutive :]
        steady = len(recent) == self.consecutive and all(c < self.epsilon for c in recent)
        if steady and elapsed >= self.min_time:
            reason = (
                f"last {self.consecutive} changes below {100 * self.epsilon:g} % "
                f"after {elapsed / 3600:.1f} h"
            )
            return Verdict("constant", changes, elapsed, reason)
        if elapsed >= self.max_time:
            return Verdict(
                "overdue",
                changes,
                elapsed,
                f"not constant after {elapsed / 3600:.1f} h (limit {self.max_time / 3600:g} h)",
            )
        if steady:
            reason = (
                f"mass steady, but only {elapsed / 3600:.1f} h of the "
                f"{self.min_time / 3600:g} h minimum"
            )
        elif changes:
            reason = f"last change {100 * changes[-1]:.2f} % (limit {100 * self.epsilon:g} %)"
        else:
            reason = "first weighing"
        return Verdict("swelling", changes, elapsed, reason)
