"""The devices the PMT protocol drives, as the protocol sees them.

These are interfaces only; :mod:`pmt_lab.station` builds objects that satisfy them from
the real drivers or the simulators. Units: g, s, mW/cm².
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


class Reading(Protocol):
    """A balance reading."""

    @property
    def mass(self) -> float:
        """Net mass in g."""
        ...

    @property
    def stable(self) -> bool:
        """Whether the balance declared it stable."""
        ...


class WeighingBalance(Protocol):
    """A balance that returns stable readings."""

    async def weigh(self, timeout: float | None = None) -> Reading:
        """Return the next stable reading (raises on timeout or fault)."""
        ...


class CureLamp(Protocol):
    """The 405 nm post-cure flood lamp."""

    async def switch_on(self) -> None:
        """Switch the output on at the configured setpoint."""
        ...

    async def switch_off(self) -> None:
        """Switch the output off and verify it by reading back."""
        ...


class IrradianceMeter(Protocol):
    """A radiometer at the film plane."""

    async def irradiance(self) -> float:
        """Return the irradiance in mW/cm²."""
        ...


@dataclass(frozen=True)
class JobDelivery:
    """What was put on the printer's USB stick."""

    filename: str
    sha256: str
    exposure: float
    """Exposure time stored in the job, s."""
    printer: str
    pixel_pitch_x: float
    """mm"""
    pixel_pitch_y: float
    """mm"""


class ExposurePrinter(Protocol):
    """The LCD printer: it gets the design's job; a person starts it on its touchscreen."""

    async def deliver_job(self, exposure: float) -> JobDelivery:
        """Write the sample's job with ``exposure`` s to the USB folder, verified."""
        ...

    async def stop_exposure(self) -> bool:
        """Stop a running exposure if the printer can be told to; return whether it
        confirmed that its LCD is dark (``False``: a person must stop it)."""
        ...


class ScanEvaluator(Protocol):
    """Scores a scanned film against its target and keeps the result with the sample."""

    async def evaluate_scan(self, path: str) -> dict[str, object]:
        """Import the scan at ``path``, evaluate it, store it; return the ``evaluate``
        summary (``mean_deviation_pct``, ``max_deviation_pct``, …)."""
        ...


class PMTDevices(Protocol):
    """Everything the PMT protocol touches."""

    balance: WeighingBalance
    lamp: CureLamp
    radiometer: IrradianceMeter
    printer: ExposurePrinter
    evaluator: ScanEvaluator | None
    """``None`` when the station has nothing to compare a scan with."""

    async def safe_state(self) -> None:
        """Lamp off (verified) and every other device idle."""
        ...
