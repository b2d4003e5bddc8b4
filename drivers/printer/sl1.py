"""Prusa SL1 (``.sl1``) writer and reader: the interchange and debug format.

A ZIP archive (UVtools ``SL1File.cs``; research/hardware.md §1.4) holding ``config.ini``
(``key = value``: ``jobDir``, ``expTime``, ``expTimeFirst``, ``layerHeight``, ``numFast`` = layer
count, …), ``prusaslicer.ini`` (the printer: ``display_pixels_x/y``, ``display_width/height``,
``display_mirror_x/y``, ``display_orientation``), thumbnails, and one 8-bit greyscale PNG per
layer named ``<jobDir>00000.png``. UVtools converts it to any native format. Layers are
written landscape (PNG width = ``display_pixels_x``), already in the printer's file grid
(the profile's transform applied), so ``display_mirror_x/y`` are 0.

Keys follow what UVtools (``SL1File.cs``) and PrusaSlicer read. UVtools maps every
``.ini`` key onto one set of properties by name (``printer_model`` and ``printerModel`` are
the same property, and ``prusaslicer.ini`` is read after ``config.ini``), so both say
``SL1``. ``numFade`` is what UVtools shows as the bottom-layer count.
``printer_settings_id`` becomes UVtools' machine name, and so the MACHINE name of an
Anycubic file it converts to: it is the profile's machine name, as in the native writer.
``printer_notes`` carries UVtools' keywords (``PRINTER_VENDOR_ANYCUBIC``,
``PRINTER_MODEL_…``, ``FILEFORMAT_…``, ``FILEVERSION_…``: its "convert to auto" picks the
target format and version from them) and the lift and wait values of the native job
between ``START_CUSTOM_VALUES`` and ``END_CUSTOM_VALUES``, separated by a literal ``\n``
as in UVtools' bundled profiles. The exposure limits are the profile's.
"""

from __future__ import annotations

import io
import struct
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from pmt_lab import __version__
from pmt_lab.drivers.errors import PrinterFileError
from pmt_lab.errors import BadInputError
from pmt_lab.printers import PrinterProfile

MAX_ENTRY = 256 * 1024 * 1024
"""Largest uncompressed archive member accepted, in bytes (zip-bomb guard)."""
MAX_PIXELS = 2**26
"""Largest layer accepted, in pixels (below Pillow's decompression-bomb limit)."""
MAX_TOTAL_PIXELS = 2**32
"""Largest job accepted, in pixels over all layers."""


@dataclass(frozen=True)
class Sl1Job:
    """A parsed ``.sl1`` archive.

    Attributes
    ----------
    job_dir
        Job name (layer file prefix).
    exposure_time, bottom_exposure_time
        Exposure of normal / first layers in s.
    layer_height
        mm.
    resolution_x, resolution_y
        Pixels.
    display_width, display_height
        mm.
    mirror_x, mirror_y
        The printer's display mirroring flags.
    layers
        Images, each (resolution_y, resolution_x) uint8.
    config, printer
        The raw ``config.ini`` and ``prusaslicer.ini`` key/values.
    bottom_layers
        ``numFade``: how many leading layers use the bottom exposure (0 when absent).
    """

    job_dir: str
    exposure_time: float
    bottom_exposure_time: float
    layer_height: float
    resolution_x: int
    resolution_y: int
    display_width: float
    display_height: float
    mirror_x: bool
    mirror_y: bool
    layers: list[NDArray[np.uint8]]
    config: dict[str, str]
    printer: dict[str, str]
    bottom_layers: int = 0

    @property
    def pixel_pitch_x(self) -> float:
        """Pitch along X in mm."""
        return self.display_width / self.resolution_x

    @property
    def pixel_pitch_y(self) -> float:
        """Pitch along Y in mm."""
        return self.display_height / self.resolution_y


NATIVE_JOB_MOTION = {
    "WaitTimeBeforeCure": 0.0,
    "BottomLiftHeight": 0.0,
    "LiftHeight": 0.0,
    "BottomLiftSpeed": 4.0,
    "LiftSpeed": 4.0,
    "RetractSpeed": 4.0,
}
"""The native one-layer job's wait (s), lift heights (mm) and speeds (mm/s)
(:func:`~pmt_lab.drivers.printer.anycubic.write_photon` defaults), passed to UVtools as
custom values so that a converted job moves as the native one does."""


def printer_notes(profile: PrinterProfile) -> str:
    """``printer_notes`` with UVtools' keywords for ``profile`` (literal ``\\n`` between
    lines, as PrusaSlicer stores multi-line values)."""
    lines = ["PRINTER_VENDOR_PRUSA3D", "PRINTER_MODEL_SL1", "PRINTER_VENDOR_ANYCUBIC"]
    lines.append(f"PRINTER_MODEL_{profile.notes_model}")
    if profile.file_format != "sl1":
        lines.append(f"FILEFORMAT_{profile.file_format.upper()}")
        lines.append(f"FILEVERSION_{profile.file_version}")
    lines += ["", "START_CUSTOM_VALUES"]
    lines += [f"{key}_{value:g}" for key, value in NATIVE_JOB_MOTION.items()]
    lines.append("END_CUSTOM_VALUES")
    return "\\n".join(lines)


def _ini(values: dict[str, object]) -> bytes:
    return "".join(f"{k} = {v}\n" for k, v in values.items()).encode("utf-8")


def _png(image: NDArray[np.uint8]) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(image, mode="L").save(buffer, format="PNG", optimize=False)
    return buffer.getvalue()


def write_sl1(
    profile: PrinterProfile,
    layers: Sequence[NDArray[np.uint8]],
    *,
    exposure_time: float,
    bottom_exposure_time: float | None = None,
    layer_height: float = 0.05,
    job_dir: str = "pmt",
    created: datetime | None = None,
    bottom_layers: int = 1,
) -> bytes:
    """Return the bytes of a ``.sl1`` archive.

    Parameters
    ----------
    profile
        Printer geometry.
    layers : sequence of (resolution_y, resolution_x) uint8
        Layer images in the file grid.
    exposure_time, bottom_exposure_time
        s; the bottom (first layer) exposure defaults to ``exposure_time``.
    layer_height
        mm.
    job_dir
        Job name; letters, digits, ``-`` and ``_`` only.
    created
        Creation time written into ``config.ini`` (default now, UTC).
    bottom_layers
        How many leading layers use ``bottom_exposure_time`` (``numFade``).

    Raises
    ------
    BadInputError
        A bad argument: no layers, a wrong image size or type, a bad job name, an
        exposure outside the profile's limits.
    """
    if not layers:
        raise BadInputError("printer job: layers: at least one layer is needed")
    if not job_dir or not all(c.isalnum() or c in "-_" for c in job_dir):
        raise BadInputError(
            f"printer job: job_dir = {job_dir!r}: letters, digits, '-' and '_' only"
        )
    for i, image in enumerate(layers):
        image = np.asanyarray(image)
        if image.shape != profile.shape or image.dtype != np.uint8:
            raise BadInputError(
                f"printer job: layer {i}: {image.shape} {image.dtype}, expected "
                f"{profile.shape} uint8 for {profile.key}"
            )
    if not isinstance(bottom_layers, int) or not 1 <= bottom_layers <= len(layers):
        raise BadInputError(
            f"printer job: bottom_layers = {bottom_layers!r}: allowed 1–{len(layers)}"
        )
    if not (isinstance(layer_height, int | float) and 0.001 <= layer_height <= 1.0):
        raise BadInputError(f"printer job: layer_height = {layer_height!r} mm: allowed 0.001–1 mm")
    bottom = exposure_time if bottom_exposure_time is None else bottom_exposure_time
    limits = profile.exposure_limits
    limits.check(profile.key, 0, bottom, bottom=True)
    limits.check(profile.key, bottom_layers, exposure_time, bottom=False)
    stamp = (created or datetime.now(UTC)).strftime("%Y-%m-%d at %H:%M:%S UTC")
    config = {
        "action": "print",
        "jobDir": job_dir,
        "expTime": f"{exposure_time:g}",
        "expTimeFirst": f"{bottom:g}",
        "fileCreationTimestamp": stamp,
        "hollow": 0,
        "layerHeight": f"{layer_height:g}",
        "materialName": "MMA-TEGDMA",
        "numFade": bottom_layers,
        "numFast": len(layers),
        "numSlow": 0,
        "printProfile": "pmt-lab",
        "printTime": f"{bottom * bottom_layers + exposure_time * (len(layers) - bottom_layers):g}",
        "printerModel": "SL1",
        "printerProfile": f"Anycubic {profile.machine_name}",
        "printerVariant": "default",
        "prusaSlicerVersion": f"pmt-lab {__version__}",
        "usedMaterial": 0,
    }
    printer = {
        "printer_technology": "SLA",
        "printer_model": "SL1",
        "printer_settings_id": profile.machine_name,
        "printer_variant": "default",
        "printer_notes": printer_notes(profile),
        "display_pixels_x": profile.resolution_x,
        "display_pixels_y": profile.resolution_y,
        "display_width": f"{profile.display_width:g}",
        "display_height": f"{profile.display_height:g}",
        "display_orientation": "landscape",
        "display_mirror_x": 0,
        "display_mirror_y": 0,
        "exposure_time": f"{exposure_time:g}",
        "initial_exposure_time": f"{bottom:g}",
        "layer_height": f"{layer_height:g}",
        "max_print_height": f"{profile.machine_z:g}",
        "min_exposure_time": f"{limits.min_exposure:g}",
        "max_exposure_time": f"{limits.max_exposure:g}",
        "min_initial_exposure_time": f"{limits.min_bottom_exposure:g}",
        "max_initial_exposure_time": f"{limits.max_bottom_exposure:g}",
    }
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("config.ini", _ini(config))
        archive.writestr("prusaslicer.ini", _ini(printer))
        for size in ((400, 400), (800, 480)):
            thumb = Image.fromarray(layers[0], mode="L").resize(size, Image.Resampling.BOX)
            archive.writestr(f"thumbnail/thumbnail{size[0]}x{size[1]}.png", _png(np.asarray(thumb)))
        for i, image in enumerate(layers):
            archive.writestr(f"{job_dir}{i:05d}.png", _png(image))
    return buffer.getvalue()


def _parse_ini(raw: bytes, name: str) -> dict[str, str]:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise PrinterFileError(f"{name} is not UTF-8 text", "SL1") from None
    values: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip() or line.lstrip().startswith(("#", ";")):
            continue
        key, sep, value = line.partition("=")
        if not sep:
            raise PrinterFileError(f"{name}: line {line[:40]!r} is not key = value", "SL1")
        values[key.strip()] = value.strip()
    return values


def _number(values: dict[str, str], key: str, name: str, kind: type[float] | type[int]) -> float:
    if key not in values:
        raise PrinterFileError(f"{name} has no {key}", "SL1")
    try:
        number = kind(values[key])
    except ValueError:
        raise PrinterFileError(f"{name}: {key} = {values[key]!r} is not a number", "SL1") from None
    if not np.isfinite(number) or number < 0:
        raise PrinterFileError(f"{name}: {key} = {values[key]!r} out of range", "SL1")
    return number


def read_sl1(data: bytes) -> Sl1Job:
    """Parse a ``.sl1`` archive (see :func:`_read_sl1`)."""
    try:
        return _read_sl1(data)
    except PrinterFileError:
        raise
    except (
        struct.error,
        ValueError,
        OverflowError,
        IndexError,
        zlib.error,
        EOFError,
        OSError,
        NotImplementedError,
        RuntimeError,  # zipfile: encrypted member
        zipfile.BadZipFile,
    ) as exc:
        # Every path is checked explicitly; this is the backstop the fuzz tests guard.
        raise PrinterFileError(f"malformed archive: {exc}", "SL1") from None


def _read_sl1(data: bytes) -> Sl1Job:
    """Parse a ``.sl1`` archive.

    Raises
    ------
    PrinterFileError
        Code ``SL1``: not a ZIP, missing or malformed ``config.ini``/``prusaslicer.ini``,
        missing or wrongly sized layer PNGs.
    """
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, NotImplementedError):
        raise PrinterFileError("not a ZIP archive", "SL1") from None
    with archive:
        members = {info.filename: info for info in archive.infolist()}

        def member(name: str) -> bytes:
            info = members.get(name)
            if info is None:
                raise PrinterFileError(f"archive has no {name}", "SL1")
            if info.file_size > MAX_ENTRY:
                raise PrinterFileError(f"{name} is larger than {MAX_ENTRY} bytes", "SL1")
            try:
                return archive.read(info)
            except (
                zipfile.BadZipFile,
                zlib.error,
                ValueError,
                OSError,
                EOFError,
                NotImplementedError,
                RuntimeError,
            ) as exc:
                raise PrinterFileError(f"cannot read {name}: {exc}", "SL1") from None

        config = _parse_ini(member("config.ini"), "config.ini")
        printer = _parse_ini(member("prusaslicer.ini"), "prusaslicer.ini")
        job_dir = config.get("jobDir", "")
        if not job_dir:
            raise PrinterFileError("config.ini has no jobDir", "SL1")
        count = int(_number(config, "numFast", "config.ini", int))
        width = int(_number(printer, "display_pixels_x", "prusaslicer.ini", int))
        height = int(_number(printer, "display_pixels_y", "prusaslicer.ini", int))
        if not (
            0 < width <= 16384
            and 0 < height <= 16384
            and width * height <= MAX_PIXELS
            and 0 < count <= 100_000
            and count * width * height <= MAX_TOTAL_PIXELS
        ):
            raise PrinterFileError(f"{count} layers of {width} × {height} px out of range", "SL1")
        layers = []
        for i in range(count):
            name = f"{job_dir}{i:05d}.png"
            try:
                with Image.open(io.BytesIO(member(name))) as png:
                    if png.size != (width, height):
                        raise PrinterFileError(
                            f"{name} is {png.size[0]} × {png.size[1]}, expected {width} × {height}",
                            "SL1",
                        )
                    layers.append(np.asarray(png.convert("L"), dtype=np.uint8))
            except (
                UnidentifiedImageError,
                Image.DecompressionBombError,
                zlib.error,
                OSError,
                ValueError,
                SyntaxError,
            ) as exc:
                raise PrinterFileError(f"{name} is not a readable PNG: {exc}", "SL1") from None
        exposure = _number(config, "expTime", "config.ini", float)
        for key in ("display_width", "display_height"):
            if _number(printer, key, "prusaslicer.ini", float) <= 0:
                raise PrinterFileError(f"prusaslicer.ini: {key} must be > 0", "SL1")
        return Sl1Job(
            job_dir=job_dir,
            exposure_time=exposure,
            bottom_exposure_time=_number(config, "expTimeFirst", "config.ini", float)
            if "expTimeFirst" in config
            else exposure,
            layer_height=_number(config, "layerHeight", "config.ini", float),
            resolution_x=width,
            resolution_y=height,
            display_width=_number(printer, "display_width", "prusaslicer.ini", float),
            display_height=_number(printer, "display_height", "prusaslicer.ini", float),
            mirror_x=printer.get("display_mirror_x", "0") == "1",
            mirror_y=printer.get("display_mirror_y", "0") == "1",
            layers=layers,
            config=config,
            printer=printer,
            bottom_layers=int(_number(config, "numFade", "config.ini", int))
            if "numFade" in config
            else 0,
        )
