"""The app's screens, one per mode (Run, Station, Samples, Measurements, Designs, Reports)."""

from pmt_lab.tui.screens.designs import DesignsScreen
from pmt_lab.tui.screens.measurements import MeasurementsScreen
from pmt_lab.tui.screens.reports import ReportsScreen
from pmt_lab.tui.screens.run import RunScreen
from pmt_lab.tui.screens.samples import SamplesScreen
from pmt_lab.tui.screens.station import StationScreen

__all__ = [
    "DesignsScreen",
    "MeasurementsScreen",
    "ReportsScreen",
    "RunScreen",
    "SamplesScreen",
    "StationScreen",
]
