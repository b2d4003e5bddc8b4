"""Argument types for numeric command-line options: finite, of the right sign, in range.

``type=float`` accepts ``nan``, ``inf`` and any sign, and argparse passes them on to
work that then runs for minutes or fills the memory (``--remesh 0.001`` reached 14 GB).
These types refuse such values where they are typed: argparse reports the option, the
value and the allowed range, and exits 2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _range_text(low: float, high: float, low_open: bool, unit: str) -> str:
    left = "(" if low_open else "["
    suffix = f" {unit}" if unit else ""
    return f"{left}{low:g}, {high:g}]{suffix}"


def real(
    low: float, high: float, *, low_open: bool = False, unit: str = ""
) -> Callable[[str], float]:
    """An argparse ``type``: a finite float in ``[low, high]`` (``(low, high]`` with
    ``low_open``), in ``unit`` (shown in the message)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        inside = (low < value if low_open else low <= value) and value <= high
        if not math.isfinite(value) or not inside:
            raise argparse.ArgumentTypeError(
                f"{text} is outside {_range_text(low, high, low_open, unit)}"
            )
        return value

    parse.__name__ = "number"  # argparse names the type in its messages
    return parse


def whole(low: int, high: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer in ``[low, high]``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text} is outside [{low}, {high}]")
        return value

    parse.__name__ = "whole number"
    return parse
