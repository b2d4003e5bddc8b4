"""The irradiation bitmap, previewed in the terminal with half-block characters.

Each character shows 2 × 1 cells of a downsampled grid (upper and lower half); a cell is
exposed when any LCD pixel under it is, so thin rods stay visible at terminal size.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray
from textual.widgets import Static
from textual.worker import Worker, WorkerState

logger = logging.getLogger(__name__)

_CHARS = {(False, False): " ", (True, False): "▀", (False, True): "▄", (True, True): "█"}


def bitmap_text(pixels: NDArray[np.bool_], width: int, height: int) -> str:
    """Render ``pixels`` into at most ``width`` × ``height`` characters.

    Parameters
    ----------
    pixels : (h, w) bool
        The bitmap, True = exposed; cropped to its exposed bounding box first.
    width, height
        Characters available (each character is 1 cell wide and 2 cells tall).
    """
    pixels = np.asanyarray(pixels, dtype=bool)
    if pixels.size == 0 or not pixels.any() or width < 1 or height < 1:
        return "(nothing exposed)"
    rows = np.flatnonzero(pixels.any(axis=1))
    cols = np.flatnonzero(pixels.any(axis=0))
    crop = pixels[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    h, w = crop.shape
    # Terminal cells are about twice as tall as wide: a character is 1 × 2 cells.
    scale = max(w / width, h / (2 * height), 1e-9)
    out_w = max(1, min(width, int(np.ceil(w / scale))))
    out_h = max(1, min(2 * height, int(np.ceil(h / scale))))
    ys = np.linspace(0, h, out_h + 1).astype(int)
    xs = np.linspace(0, w, out_w + 1).astype(int)
    cells = np.zeros((out_h + (out_h % 2), out_w), dtype=bool)
    row_any = np.maximum.reduceat(crop, ys[:-1].clip(max=h - 1), axis=0)
    grid = np.maximum.reduceat(row_any, xs[:-1].clip(max=w - 1), axis=1)
    cells[:out_h] = grid[:out_h, :out_w]
    lines = []
    for r in range(0, cells.shape[0], 2):
        lines.append(
            "".join(_CHARS[bool(a), bool(b)] for a, b in zip(cells[r], cells[r + 1], strict=True))
        )
    return "\n".join(lines)


class BitmapPreview(Static):
    """Shows a bitmap scaled to the widget's size; the downsampling runs on a thread."""

    DEFAULT_CSS = """
    BitmapPreview { width: 1fr; height: 1fr; color: $accent; }
    """

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__("", id=id)
        self._pixels: NDArray[np.bool_] | None = None

    def show(self, pixels: NDArray[np.bool_] | None) -> None:
        """Show ``pixels`` (``None``: no bitmap)."""
        self._pixels = pixels
        self._render_soon()

    def on_resize(self) -> None:
        self._render_soon()

    def _render_soon(self) -> None:
        if self._pixels is None:
            self.update("(no bitmap)")
            return
        pixels = self._pixels
        w, h = max(self.size.width, 10), max(self.size.height, 4)

        def work() -> str:
            return bitmap_text(pixels, w, h)

        self.run_worker(work, thread=True, exclusive=True, group="bitmap", exit_on_error=False)

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        if event.worker.group == "bitmap" and event.state == WorkerState.SUCCESS:
            self.update(str(event.worker.result))
