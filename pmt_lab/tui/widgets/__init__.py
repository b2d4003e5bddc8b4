"""Reusable widgets of the TUI; each carries its own ``DEFAULT_CSS``."""

from pmt_lab.tui.widgets.banner import HazardBanner, StationBar
from pmt_lab.tui.widgets.bitmap import BitmapPreview, bitmap_text
from pmt_lab.tui.widgets.countdown import Countdown

__all__ = ["BitmapPreview", "Countdown", "HazardBanner", "StationBar", "bitmap_text"]
