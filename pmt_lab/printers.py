"""Printer profiles: the LCD's pixel grid, its orientation and the file the printer reads.

Pitch and resolution always come from a profile, never from a constant (paper facts,
"Printer"). The paper names an Anycubic Photon Mono 2 *and* a 51 µm pitch; the Mono 2's panel
is 4096 × 2560 px over 143.36 × 89.60 mm = 35 µm, while 51 µm is the original Photon Mono /
Mono SE (1620 × 2560 px over 82.62 × 130.56 mm). :func:`pitch_note` says so to the user.
Geometry: UVtools' PrusaSlicer printer profiles and ``AnycubicFile.cs`` (research/hardware.md
§1.1, §1.3).

Exposure limits (:class:`ExposureLimits`) belong to the profile: every shipped Anycubic
profile takes them from UVtools' bundled PrusaSlicer printer profile of the same machine
(``PrusaSlicer/printer/Anycubic Photon Mono 2.ini``, ``… Mono X 6K.ini``, ``… Mono.ini``,
``… Mono SE.ini``: ``min_exposure_time = 1``, ``max_exposure_time = 120``,
``min_initial_exposure_time = 1``, ``max_initial_exposure_time = 300``); each profile's
``exposure_limits.source`` names its file. The same files give the container version
(``FILEVERSION_…`` in ``printer_notes``): 517 for the Mono 2, 516 for the Mono X 6K, Mono
and Mono SE.

Orientation: :attr:`PrinterProfile.transform` maps a design bitmap *as seen from above the
LCD* (film lying on the screen) to the file's pixel grid. Public sources disagree (UVtools
reports every Anycubic file as mirrored horizontally; photonic-etcher, which also lays a
workpiece on the LCD, rotates Mono 2 images by 180°), so every shipped transform is marked
unverified until the calibration pattern has been measured on the real unit.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from pmt_lab.errors import BadInputError

FileFormat = Literal["pm3n", "pwmb", "pwma", "pwmo", "pwms", "sl1"]
Transform = Literal["none", "mirror-x", "mirror-y", "rotate-180"]


class ExposureLimits(BaseModel):
    """Exposure times a printer accepts, s, and where the numbers come from.

    Bottom layers (the first ``bottom_layers`` of a job; a one-layer job's only layer)
    use the ``bottom`` limits, the others the normal ones. A one-layer job also writes
    its exposure as the HEADER's normal exposure, so it must satisfy both.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", use_attribute_docstrings=True)

    min_exposure: float = Field(gt=0)
    """Shortest normal-layer exposure, s."""
    max_exposure: float = Field(gt=0)
    """Longest normal-layer exposure, s."""
    min_bottom_exposure: float = Field(gt=0)
    """Shortest bottom-layer exposure, s."""
    max_bottom_exposure: float = Field(gt=0)
    """Longest bottom-layer exposure, s."""
    source: str
    """Where the limits come from (file and keys)."""

    def check(self, profile_key: str, layer: int, exposure: float, *, bottom: bool) -> None:
        """Raise `BadInputError` when ``exposure`` (s) is outside the limits.

        Parameters
        ----------
        profile_key
            Named in the message.
        layer
            Layer index, named in the message.
        exposure
            s.
        bottom
            Use the bottom-layer limits.
        """
        low, high = (
            (self.min_bottom_exposure, self.max_bottom_exposure)
            if bottom
            else (self.min_exposure, self.max_exposure)
        )
        if not (isinstance(exposure, int | float) and low <= exposure <= high):
            kind = "bottom-layer" if bottom else "normal-layer"
            raise BadInputError(
                f"printer job: layer {layer} exposure = {exposure!r} s is outside "
                f"{profile_key}'s {kind} limits {low:g}–{high:g} s (from {self.source})"
            )


def _uvtools_limits(machine: str) -> ExposureLimits:
    """The limits of UVtools' bundled PrusaSlicer profile ``Anycubic <machine>.ini``."""
    return ExposureLimits(
        min_exposure=1.0,
        max_exposure=120.0,
        min_bottom_exposure=1.0,
        max_bottom_exposure=300.0,
        source=(
            f"UVtools PrusaSlicer/printer/Anycubic {machine}.ini: min/max_exposure_time "
            "1/120 s, min/max_initial_exposure_time 1/300 s"
        ),
    )


GENERIC_LIMITS = ExposureLimits(
    min_exposure=1.0,
    max_exposure=120.0,
    min_bottom_exposure=1.0,
    max_bottom_exposure=300.0,
    source=(
        "UVtools SL1File.cs printer defaults: Min/MaxExposureTime 1/120 s, "
        "Min/MaxInitialExposureTime 1/300 s"
    ),
)
"""Limits for a profile that declares none."""


class PrinterProfile(BaseModel):
    """One printer model's LCD and file format. Lengths in mm."""

    model_config = ConfigDict(frozen=True, extra="forbid", use_attribute_docstrings=True)

    key: str
    """Profile name used in config and on the command line, e.g. ``photon-mono-2``."""
    machine_name: str
    """Machine name written into the file (Anycubic MACHINE table)."""
    resolution_x: int = Field(gt=0, le=16384)
    """LCD pixels along X (the file's row length)."""
    resolution_y: int = Field(gt=0, le=16384)
    """LCD pixels along Y (the file's number of rows)."""
    display_width: float = Field(gt=0, le=1000)
    """Active LCD width along X in mm."""
    display_height: float = Field(gt=0, le=1000)
    """Active LCD height along Y in mm."""
    machine_z: float = Field(gt=0, le=1000)
    """Z travel in mm."""
    file_format: FileFormat
    """Native job file extension."""
    file_version: int
    """Anycubic container version written (515, 516 or 517); 0 for ``sl1``."""
    exposure_limits: ExposureLimits = Field(default_factory=lambda: GENERIC_LIMITS)
    """Exposure times the printer accepts (with their source); a profile without its own
    takes UVtools' defaults for an SL1-style printer (:data:`GENERIC_LIMITS`)."""
    transform: Transform = "none"
    """Design (seen from above) → file grid: ``none``, ``mirror-x``, ``mirror-y``,
    ``rotate-180``."""
    transform_verified: bool = False
    """True once the calibration pattern confirmed :attr:`transform` on the real unit."""
    notes: str = ""
    """What the user should know about this profile."""

    @property
    def notes_model(self) -> str:
        """The model keyword of UVtools' printer notes, e.g. ``PHOTON_MONO_2``
        (``PRINTER_MODEL_PHOTON_MONO_2``)."""
        return self.key.upper().replace("-", "_")

    @property
    def pixel_pitch_x(self) -> float:
        """Pixel pitch along X in mm."""
        return self.display_width / self.resolution_x

    @property
    def pixel_pitch_y(self) -> float:
        """Pixel pitch along Y in mm."""
        return self.display_height / self.resolution_y

    @property
    def pixel_size_um(self) -> float:
        """The larger pitch in µm (what Anycubic's HEADER stores)."""
        return max(self.pixel_pitch_x, self.pixel_pitch_y) * 1000.0

    @property
    def shape(self) -> tuple[int, int]:
        """Bitmap shape ``(rows, columns) = (resolution_y, resolution_x)``."""
        return (self.resolution_y, self.resolution_x)

    def to_file_grid(self, design: ArrayLike) -> NDArray[np.uint8]:
        """Apply :attr:`transform` to a design bitmap.

        Parameters
        ----------
        design : (resolution_y, resolution_x) uint8 or bool
            Pixels as seen from above the LCD; bool ``True`` becomes 255, uint8 values are
            kept (0 dark, 255 exposed).

        Returns
        -------
        grid : (resolution_y, resolution_x) uint8
            Pixels in the file's row order.
        """
        image = np.asanyarray(design)
        if image.shape != self.shape:
            size = f"{image.shape[1]} × {image.shape[0]} px" if image.ndim == 2 else image.shape
            raise BadInputError(
                f"bitmap is {size}; {self.key} needs {self.resolution_x} × {self.resolution_y}"
            )
        if image.dtype not in (np.dtype(bool), np.dtype(np.uint8)):
            # A float or int bitmap of 0/1 would become values 1 (dark after PW0): refuse.
            raise BadInputError(
                f"bitmap dtype is {image.dtype}; expected bool (True = expose) or uint8 "
                "(0 dark, 255 exposed)"
            )
        grid = np.where(image > 0, np.uint8(255), np.uint8(0)) if image.dtype == bool else image
        grid = grid.astype(np.uint8, copy=False)
        return self._apply(grid)

    def from_file_grid(self, grid: ArrayLike) -> NDArray[np.uint8]:
        """Undo :attr:`transform` (every transform here is its own inverse)."""
        return self._apply(np.asanyarray(grid, dtype=np.uint8))

    def _apply(self, grid: NDArray[np.uint8]) -> NDArray[np.uint8]:
        if self.transform == "mirror-x":
            return np.ascontiguousarray(grid[:, ::-1])
        if self.transform == "mirror-y":
            return np.ascontiguousarray(grid[::-1, :])
        if self.transform == "rotate-180":
            return np.ascontiguousarray(grid[::-1, ::-1])
        return np.ascontiguousarray(grid)


PROFILES: dict[str, PrinterProfile] = {
    p.key: p
    for p in (
        PrinterProfile(
            key="photon-mono-2",
            machine_name="Photon Mono 2",
            resolution_x=4096,
            resolution_y=2560,
            display_width=143.36,
            display_height=89.60,
            machine_z=165.0,
            file_format="pm3n",
            file_version=517,
            exposure_limits=_uvtools_limits("Photon Mono 2"),
            transform="rotate-180",
            notes=(
                "35 µm pixels (143.36 mm / 4096). The paper quotes 51 µm, which is the "
                "original Photon Mono / Mono SE; patterns are rasterised at 35 µm here. "
                "Rotation from photonic-etcher; confirm with the calibration pattern."
            ),
        ),
        PrinterProfile(
            key="photon-mono-x-6k",
            machine_name="Photon Mono X 6K",
            resolution_x=5760,
            resolution_y=3600,
            display_width=198.15,
            display_height=123.84,
            machine_z=245.0,
            file_format="pwmb",
            file_version=516,
            exposure_limits=_uvtools_limits("Photon Mono X 6K"),
            notes=(
                "Photon Mono X 6K (.pwmb, container 516 as in UVtools' profile of this "
                "machine; the M3 Plus shares the extension but UVtools' M3 Plus profile "
                "writes 517), 34.4 µm pixels. Orientation unverified."
            ),
        ),
        PrinterProfile(
            key="photon-mono",
            machine_name="Photon Mono",
            resolution_x=1620,
            resolution_y=2560,
            display_width=82.62,
            display_height=130.56,
            machine_z=165.0,
            file_format="pwmo",
            file_version=516,
            exposure_limits=_uvtools_limits("Photon Mono"),
            notes="51 µm pixels: the pitch the paper quotes. Orientation unverified.",
        ),
        PrinterProfile(
            key="photon-mono-se",
            machine_name="Photon Mono SE",
            resolution_x=1620,
            resolution_y=2560,
            display_width=82.62,
            display_height=130.56,
            machine_z=160.0,
            file_format="pwms",
            file_version=516,
            exposure_limits=_uvtools_limits("Photon Mono SE"),
            notes="51 µm pixels: the pitch the paper quotes. Orientation unverified.",
        ),
    )
}
"""Shipped profiles by key."""

DEFAULT_PROFILE = "photon-mono-2"


def get_profile(key: str) -> PrinterProfile:
    """Return the shipped profile ``key``.

    Raises
    ------
    BadInputError
        Unknown key; the message lists the known ones.
    """
    try:
        return PROFILES[key]
    except KeyError:
        known = ", ".join(sorted(PROFILES))
        raise BadInputError(f"unknown printer profile {key!r}; known: {known}") from None


PAPER_PITCH = 0.051
"""The pixel pitch the paper states, in mm."""


def pitch_note(profile: PrinterProfile) -> str:
    """Explain how ``profile``'s pitch relates to the paper's 51 µm claim."""
    pitch_um = profile.pixel_pitch_x * 1000.0
    if abs(profile.pixel_pitch_x - PAPER_PITCH) < 0.0005:
        return (
            f"{profile.machine_name}: {pitch_um:.1f} µm pixels, the pitch the paper states (51 µm)."
        )
    return (
        f"{profile.machine_name}: {pitch_um:.1f} µm pixels "
        f"({profile.display_width:g} mm / {profile.resolution_x} px). The paper states 51 µm, "
        "which is the original Photon Mono / Mono SE; a pattern sized in mm is rasterised at "
        f"{pitch_um:.1f} µm here, so it has {PAPER_PITCH / profile.pixel_pitch_x:.2f}× as many "
        "pixels per mm as on a 51 µm panel."
    )
