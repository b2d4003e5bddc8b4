"""Writer and reader of the Anycubic Photon Workshop container (``.pm3n``, ``.pwmb``, …).

Layout (little-endian; research/hardware.md §1.3, cross-checked with UVtools'
``AnycubicFile.cs``): a FileMark (``ANYCUBIC`` + version + table addresses; 48/52/56 bytes
for v515/516/517), then HEADER, PREVIEW (224 × 168 RGB565), the layer colour table, LAYERDEF
(one 32-byte record per layer, with its own exposure time), EXTRA, MACHINE, SOFTWARE, MODEL,
and the PW0 layer images. Named tables start with a 12-byte NUL-padded name and a u32 length
that *excludes* the 16-byte prefix for HEADER, LAYERDEF and EXTRA (whose length is always
written as 24) and *includes* it for PREVIEW, MACHINE and MODEL. The writer follows UVtools'
write order, so a one-layer v517 file has the fixed offsets of the table in hardware.md.

The reader is the printer simulator's validator: any malformed input raises
:class:`~pmt_lab.drivers.errors.PrinterFileError` whose ``code`` names the table at fault,
and it never allocates more than the declared image sizes allow.
"""

from __future__ import annotations

import logging
import platform
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from pmt_lab import __version__
from pmt_lab.drivers.errors import PrinterFileError
from pmt_lab.drivers.printer.pw0 import decode_pw0, encode_pw0, pw0_runs
from pmt_lab.errors import BadInputError
from pmt_lab.printers import PrinterProfile

logger = logging.getLogger(__name__)

MARK = b"ANYCUBIC"
VERSIONS = (515, 516, 517)
"""Container versions this module writes and reads."""
TABLES = {515: 5, 516: 8, 517: 9}
"""NumberOfTables by version."""
HEADER_LENGTH = {515: 80, 516: 84, 517: 92}
"""HEADER TableLength (payload bytes) by version."""
MAX_FILE_VERSION = {"pm3n": 517, "pwmb": 517, "pwma": 516, "pwmo": 516, "pwms": 516}
"""MACHINE.MaxFileVersion by extension (the newest version the extension allows)."""
PREVIEW_SIZE = (224, 168)
MACHINE_BACKGROUND = 6506241
MAX_LAYERS = 100_000
MAX_RESOLUTION = 16384
MAX_PIXELS = 2**27
"""Largest layer accepted, in pixels (a 16K panel, 15120 × 6230, is 94 M)."""

# Table layouts, shared by the writer and the reader (all little-endian).
TABLE_PREFIX = struct.Struct("<12sI")
"""A named table's prefix: NUL-padded name, TableLength."""
FILEMARK = struct.Struct("<12sII")
"""``ANYCUBIC`` mark, version, NumberOfTables; the table addresses (u32 each, in
:func:`table_order`) follow."""
HEADER = struct.Struct("<10f3I2f4s4I")
"""HEADER payload common to every version: pixel size (µm), layer height, exposure, wait
before cure, bottom exposure, bottom layers, lift height, lift speed, retract speed, volume
(f32); anti-aliasing, resolution x, y (u32); weight, price (f32); currency; per-layer flag,
print time, transition layer count and type (u32)."""
HEADER_516 = struct.Struct("<I")
"""HEADER addition from v516: the (non-TSMC) mode."""
HEADER_517 = struct.Struct("<HHI")
"""HEADER addition from v517: grey, blur level, resin type."""
PREVIEW = struct.Struct("<I4sI")
"""PREVIEW payload head: width, ``x`` separator, height; RGB565 pixels follow."""
COLOR_TABLE = struct.Struct("<II")
"""Layer colour table head: use-full-greyscale flag, grey count; greys and a u32 follow."""
LAYER_COUNT = struct.Struct("<I")
"""LAYERDEF payload head: the layer count; one :data:`LAYER_RECORD` per layer follows."""
LAYER_RECORD = struct.Struct("<II4fII")
"""One LAYERDEF record: data address, data length, lift height, lift speed, exposure time,
layer height, non-zero pixel count, reserved."""
EXTRA = struct.Struct("<I6fI6f")
"""EXTRA payload: bottom then normal lift settings (count 2, two lift heights and speeds,
retract speeds)."""
MACHINE = struct.Struct("<96s16sII3fII")
"""MACHINE payload: machine name, layer image format, max anti-aliasing, property fields,
display width, height, machine Z (mm), max file version, background colour."""
SOFTWARE = struct.Struct("<32sI128s")
"""SOFTWARE table (no name prefix): software name, TableLength (164), version, OS and OpenGL
strings."""
MODEL = struct.Struct("<6fIf")
"""MODEL payload: bounding box min x, y, z and max x, y, z (mm), supports flag, scale."""


def table_order(version: int) -> tuple[str, ...]:
    """The tables in the order their addresses stand in the FileMark of ``version``."""
    names = ["header", "software", "preview", "colortable", "layerdef", "extra"]
    if version >= 516:
        names.append("machine")
    names.append("layerimage")
    if version >= 517:
        names.append("model")
    return tuple(names)


@dataclass(frozen=True)
class PhotonLayer:
    """One layer to write.

    Attributes
    ----------
    image : (resolution_y, resolution_x) uint8
        Pixels in the file grid (0 dark, 255 exposed).
    exposure_time
        Exposure of this layer in s.
    layer_height
        Layer thickness in mm.
    lift_height, lift_speed
        Lift after the layer in mm and mm/s.
    """

    image: NDArray[np.uint8]
    exposure_time: float
    layer_height: float = 0.05
    lift_height: float = 0.0
    lift_speed: float = 4.0


@dataclass(frozen=True)
class LayerRecord:
    """One LAYERDEF record as read (addresses are absolute file offsets)."""

    data_address: int
    data_length: int
    lift_height: float
    lift_speed: float
    exposure_time: float
    layer_height: float
    non_zero_pixels: int


@dataclass
class PhotonFile:
    """A parsed container; layer images decode on demand with :meth:`layer_image`."""

    version: int
    machine_name: str
    resolution_x: int
    resolution_y: int
    pixel_size_um: float
    display_width: float
    display_height: float
    machine_z: float
    exposure_time: float
    bottom_exposure_time: float
    bottom_layers: float
    layer_height: float
    lift_height: float
    lift_speed: float
    retract_speed: float
    wait_before_cure: float
    per_layer_settings: bool
    print_time: int
    software: str
    layers: list[LayerRecord]
    addresses: dict[str, int]
    """FileMark table addresses by name (``header``, ``preview``, ``layerdef``…)."""
    data: bytes = field(repr=False)
    warnings: list[str] = field(default_factory=list)
    """What the reader overlooked where UVtools does too (bytes after a layer's image, a
    cut final run, bytes after the last layer); each is also logged as a warning."""

    @property
    def pixel_pitch_x(self) -> float:
        """Pitch along X in mm (display width / resolution; HEADER only has the max)."""
        if self.display_width > 0:
            return self.display_width / self.resolution_x
        return self.pixel_size_um / 1000.0

    @property
    def pixel_pitch_y(self) -> float:
        """Pitch along Y in mm."""
        if self.display_height > 0:
            return self.display_height / self.resolution_y
        return self.pixel_size_um / 1000.0

    def layer_rle(self, index: int) -> bytes:
        """The PW0 bytes of layer ``index``."""
        layer = self.layers[index]
        return self.data[layer.data_address : layer.data_address + layer.data_length]

    def layer_image(self, index: int) -> NDArray[np.uint8]:
        """Decode layer ``index`` to a (resolution_y, resolution_x) uint8 image."""
        return decode_pw0(
            self.layer_rle(index), self.resolution_x, self.resolution_y, tolerant=True
        )


# --------------------------------------------------------------------------- writing


def _name(text: str, size: int = 12) -> bytes:
    raw = text.encode("utf-8")[: size - 1]
    return raw + b"\0" * (size - len(raw))


def preview_rgb565(image: NDArray[np.uint8]) -> bytes:
    """A 224 × 168 RGB565 (little-endian u16) thumbnail of a layer, white on black."""
    thumb = Image.fromarray(image, mode="L").resize(PREVIEW_SIZE, Image.Resampling.BOX)
    grey = np.asarray(thumb, dtype=np.uint16)
    rgb565 = ((grey >> 3) << 11) | ((grey >> 2) << 5) | (grey >> 3)
    return rgb565.astype("<u2").tobytes()


def _bounding_box_mm(layers: Sequence[PhotonLayer], profile: PrinterProfile) -> tuple[float, ...]:
    rows = np.zeros(profile.resolution_y, dtype=bool)
    cols = np.zeros(profile.resolution_x, dtype=bool)
    for layer in layers:
        lit = layer.image > 0
        rows |= lit.any(axis=1)
        cols |= lit.any(axis=0)
    if not rows.any():
        return (0.0, 0.0, 0.0, 0.0)
    r = np.flatnonzero(rows)
    c = np.flatnonzero(cols)
    px, py = profile.pixel_pitch_x, profile.pixel_pitch_y
    half_w, half_h = profile.display_width / 2, profile.display_height / 2
    return (
        round(c[0] * px - half_w, 4),
        round(r[0] * py - half_h, 4),
        round((c[-1] + 1) * px - half_w, 4),
        round((r[-1] + 1) * py - half_h, 4),
    )


def stored_lit_pixels(image: NDArray[np.uint8]) -> int:
    """Pixels of ``image`` that stay lit in PW0 (values 1–15 encode as code 0: dark)."""
    return int(np.count_nonzero(np.asanyarray(image) >= 16))


def needs_per_layer_settings(layers: Sequence[PhotonLayer], bottom_layers: int) -> bool:
    """True when some layer's exposure, height or lift differs from what the HEADER and
    EXTRA say for its kind (bottom layers: layer 0's values; normal layers: the first
    normal layer's), so that the printer must read each LAYERDEF record."""

    def key(layer: PhotonLayer) -> tuple[float, float, float, float]:
        return (layer.exposure_time, layer.layer_height, layer.lift_height, layer.lift_speed)

    bottom = [key(layer) for layer in layers[:bottom_layers]]
    normal = [key(layer) for layer in layers[bottom_layers:]]
    return len(set(bottom)) > 1 or len(set(normal)) > 1


def _bad(message: str) -> BadInputError:
    return BadInputError(f"printer job: {message}")


def _check_number(name: str, value: object, low: float, high: float, unit: str) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if not ok or not (low <= value <= high):  # type: ignore[operator]
        raise _bad(f"{name} = {value!r} {unit}: allowed {low:g}–{high:g} {unit}")


@dataclass(frozen=True)
class _Job:
    """What :func:`write_photon` was asked for; the per-table writers read it."""

    profile: PrinterProfile
    layers: Sequence[PhotonLayer]
    version: int
    retract_speed: float
    wait_before_cure: float
    bottom_layers: int

    @property
    def first(self) -> PhotonLayer:
        """Layer 0 (its exposure and lift are the bottom layers')."""
        return self.layers[0]

    @property
    def normal(self) -> PhotonLayer:
        """The first normal layer (the last layer when every layer is a bottom layer)."""
        return self.layers[min(self.bottom_layers, len(self.layers) - 1)]


def _check_job(job: _Job) -> None:
    """Reject what the printer would not accept, naming field, value and allowed range."""
    profile, layers, version = job.profile, job.layers, job.version
    bottom_layers = job.bottom_layers
    if version not in VERSIONS:
        raise _bad(f"version = {version!r}: allowed {', '.join(map(str, VERSIONS))}")
    if not layers:
        raise _bad("layers: at least one layer is needed")
    if len(layers) > MAX_LAYERS:
        raise _bad(f"{len(layers)} layers: at most {MAX_LAYERS}")
    if not isinstance(bottom_layers, int) or not 1 <= bottom_layers <= len(layers):
        raise _bad(f"bottom_layers = {bottom_layers!r}: allowed 1–{len(layers)}")
    _check_number("retract_speed", job.retract_speed, 0.1, 100.0, "mm/s")
    _check_number("wait_before_cure", job.wait_before_cure, 0.0, 600.0, "s")
    limits = profile.exposure_limits
    for i, layer in enumerate(layers):
        image = np.asanyarray(layer.image)
        if image.shape != profile.shape or image.dtype != np.uint8:
            raise _bad(
                f"layer {i}: image {image.shape} {image.dtype}, expected {profile.shape} uint8 "
                f"for {profile.key}"
            )
        _check_number(f"layer {i} layer_height", layer.layer_height, 0.001, 1.0, "mm")
        _check_number(f"layer {i} lift_height", layer.lift_height, 0.0, profile.machine_z, "mm")
        _check_number(f"layer {i} lift_speed", layer.lift_speed, 0.1, 100.0, "mm/s")
        limits.check(profile.key, i, layer.exposure_time, bottom=i < bottom_layers)
    if bottom_layers == len(layers):
        # No normal layer: the HEADER's normal exposure is the last layer's (a one-layer
        # job's only exposure), so it must also be a valid normal exposure.
        limits.check(profile.key, len(layers) - 1, layers[-1].exposure_time, bottom=False)


def _table(name: str, length: int) -> bytes:
    return TABLE_PREFIX.pack(name.encode("ascii"), length)


def _header_table(job: _Job) -> bytes:
    normal, profile, wait = job.normal, job.profile, job.wait_before_cure
    header = HEADER.pack(
        profile.pixel_size_um,
        normal.layer_height,
        normal.exposure_time,
        wait,
        job.first.exposure_time,
        float(job.bottom_layers),
        normal.lift_height,  # the HEADER's lift is the normal layers' (bottom: EXTRA)
        normal.lift_speed,
        job.retract_speed,
        0.0,  # volume in ml
        1,  # anti-aliasing
        profile.resolution_x,
        profile.resolution_y,
        0.0,  # weight in g
        0.0,  # price
        b"$\0\0\0",
        # Per-layer settings only when layers really differ: UVtools never sets the flag
        # for Anycubic files by default (prints stopping after the first layer).
        int(needs_per_layer_settings(job.layers, job.bottom_layers)),
        int(round(sum(layer.exposure_time + wait for layer in job.layers))),
        0,  # transition layer count
        0,  # transition layer type
    )
    if job.version >= 516:
        header += HEADER_516.pack(0)  # basic (not TSMC) mode
    if job.version >= 517:
        header += HEADER_517.pack(0, 0, 0)  # grey, blur level, resin type
    return _table("HEADER", len(header)) + header


def _preview_table(image: NDArray[np.uint8]) -> bytes:
    pixels = preview_rgb565(image)
    w, h = PREVIEW_SIZE
    return _table("PREVIEW", 28 + len(pixels)) + PREVIEW.pack(w, b"x\0\0\0", h) + pixels


def _color_table() -> bytes:
    return COLOR_TABLE.pack(0, 16) + b"\xff" * 16 + struct.pack("<I", 0)


def _extra_table(job: _Job) -> bytes:
    first, normal, retract_speed = job.first, job.normal, job.retract_speed
    return _table("EXTRA", 24) + EXTRA.pack(
        2,
        *(first.lift_height, first.lift_speed, retract_speed, 0.0, first.lift_speed),
        retract_speed,
        2,
        *(normal.lift_height, normal.lift_speed, retract_speed, 0.0),
        normal.lift_speed,
        retract_speed,
    )


def _machine_table(profile: PrinterProfile, version: int) -> bytes:
    return _table("MACHINE", 156) + MACHINE.pack(
        _name(profile.machine_name, 96),
        _name("pw0Img", 16),
        16,
        7 if version >= 517 else 1,
        profile.display_width,
        profile.display_height,
        profile.machine_z,
        MAX_FILE_VERSION.get(profile.file_format, version),
        MACHINE_BACKGROUND,
    )


def _software_table() -> bytes:
    system = f"{platform.system().lower()}-{platform.machine()}"
    strings = _name(__version__, 32) + _name(system, 64) + _name("3.3-CoreProfile", 32)
    return SOFTWARE.pack(_name("pmt-lab", 32), 164, strings)


def _model_table(layers: Sequence[PhotonLayer], profile: PrinterProfile) -> bytes:
    min_x, min_y, max_x, max_y = _bounding_box_mm(layers, profile)
    height = sum(layer.layer_height for layer in layers)
    return _table("MODEL", 48) + MODEL.pack(min_x, min_y, 0.0, max_x, max_y, height, 0, 0.0)


def _layerdef_table(
    layers: Sequence[PhotonLayer], encoded: Sequence[bytes], image_address: int
) -> bytes:
    """LAYERDEF for layer images stored one after the other from ``image_address``."""
    records = bytearray()
    address = image_address
    for layer, rle in zip(layers, encoded, strict=True):
        records += LAYER_RECORD.pack(
            address,
            len(rle),
            layer.lift_height,
            layer.lift_speed,
            layer.exposure_time,
            layer.layer_height,
            stored_lit_pixels(layer.image),
            0,
        )
        address += len(rle)
    length = LAYER_COUNT.size + LAYER_RECORD.size * len(layers)
    return _table("LAYERDEF", length) + LAYER_COUNT.pack(len(layers)) + bytes(records)


def write_photon(
    profile: PrinterProfile,
    layers: Sequence[PhotonLayer],
    *,
    version: int | None = None,
    retract_speed: float = 4.0,
    wait_before_cure: float = 0.0,
    bottom_layers: int = 1,
) -> bytes:
    """Return the bytes of a job file for ``profile``.

    Parameters
    ----------
    profile
        Printer geometry, machine name and default version.
    layers
        One or more layers; images already in the file grid
        (:meth:`PrinterProfile.to_file_grid`).
    version
        515, 516 or 517 (default: the profile's).
    retract_speed
        Retract speed in mm/s.
    wait_before_cure
        Rest time before each exposure in s.
    bottom_layers
        How many leading layers count as bottom layers (exposure of layer 0).

    Raises
    ------
    BadInputError
        An argument the printer would not accept (wrong image size or type, an exposure
        outside the profile's :class:`~pmt_lab.printers.ExposureLimits`,
        an unknown version, …); the message names the field, the value and the range.
    """
    version = profile.file_version if version is None else version
    job = _Job(profile, layers, version, retract_speed, wait_before_cure, bottom_layers)
    _check_job(job)
    encoded = [encode_pw0(layer.image) for layer in layers]
    order = table_order(version)
    # Tables in UVtools' write order (LAYERDEF is sized now and filled in last, once the
    # image addresses are known). v515 has no EXTRA table: UVtools points it at the images.
    tables: dict[str, bytes] = {
        "header": _header_table(job),
        "preview": _preview_table(layers[0].image),
        "colortable": _color_table(),
        "layerdef": _layerdef_table(layers, encoded, 0),
    }
    if version >= 516:
        tables["extra"] = _extra_table(job)
        tables["machine"] = _machine_table(profile, version)
    if version >= 517:
        tables["software"] = _software_table()
        tables["model"] = _model_table(layers, profile)
    out = bytearray(FILEMARK.size + 4 * len(order))
    addresses = dict.fromkeys(order, 0)
    for name, table in tables.items():
        addresses[name] = len(out)
        out += table
    addresses["layerimage"] = len(out)
    if version == 515:
        addresses["extra"] = len(out)
    layerdef = _layerdef_table(layers, encoded, len(out))
    out[addresses["layerdef"] : addresses["layerdef"] + len(layerdef)] = layerdef
    for rle in encoded:
        out += rle
    out[: FILEMARK.size] = FILEMARK.pack(MARK, version, TABLES[version])
    struct.pack_into(f"<{len(order)}I", out, FILEMARK.size, *(addresses[n] for n in order))
    return bytes(out)


# --------------------------------------------------------------------------- reading


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def unpack(self, layout: struct.Struct | str, offset: int, part: str) -> tuple[object, ...]:
        layout = struct.Struct(layout) if isinstance(layout, str) else layout
        if offset < 0 or offset + layout.size > len(self.data):
            raise PrinterFileError(
                f"{part} at offset {offset} runs past the end of the file ({len(self.data)} bytes)",
                part,
            )
        return layout.unpack_from(self.data, offset)

    def name(self, offset: int, part: str, size: int = 12) -> str:
        (raw,) = self.unpack(f"{size}s", offset, part)
        assert isinstance(raw, bytes)
        return _text(raw)

    def table(self, offset: int, name: str) -> int:
        found = self.name(offset, name)
        if found != name:
            raise PrinterFileError(f"expected table {name!r} at {offset}, found {found!r}", name)
        (length,) = self.unpack("<I", offset + 12, name)
        assert isinstance(length, int)
        return length


def _text(raw: object) -> str:
    assert isinstance(raw, bytes)
    return raw.split(b"\0", 1)[0].decode("utf-8", errors="replace")


def _finite(values: Sequence[object], part: str) -> list[float]:
    out = []
    for value in values:
        assert isinstance(value, float)
        if not np.isfinite(value):
            raise PrinterFileError(f"{part} holds a non-finite number", part)
        out.append(value)
    return out


#: Range of each setting a printer could act on ((low, high], low itself allowed when the
#: low end is 0): a header read as 1e38 s of exposure or −1 mm of layer height is a
#: corrupt file, not a job (the PMT job: one 0.05 mm layer, 80–90 s).
PLAUSIBLE_SETTINGS: dict[str, tuple[float, float]] = {
    "exposure_time": (0.0, 3600.0),
    "bottom_exposure_time": (0.0, 3600.0),
    "bottom_layers": (0.0, 100000.0),
    "layer_height": (0.0, 100.0),
    "lift_height": (0.0, 1000.0),
    "lift_speed": (0.0, 100000.0),
    "retract_speed": (0.0, 100000.0),
    "wait_before_cure": (0.0, 3600.0),
}


def check_plausible(settings: dict[str, float]) -> None:
    """Raise :class:`PrinterFileError` (``HEADER`` or ``LAYERDEF``) for a setting outside
    :data:`PLAUSIBLE_SETTINGS` (per-layer names end in the header's key)."""
    for name, value in settings.items():
        key = name.split()[-1]
        low, high = PLAUSIBLE_SETTINGS[key]
        if not (low <= value <= high) or (key == "layer_height" and name == key and value <= 0):
            part = "LAYERDEF" if name.startswith("layer ") else "HEADER"
            raise PrinterFileError(
                f"{name} {value:g} is outside the plausible [{low:g}, {high:g}]", part
            )


def read_photon(data: bytes, *, validate_layers: bool = True) -> PhotonFile:
    """Parse a container.

    Parameters
    ----------
    data
        The whole file.
    validate_layers
        Also check that every layer's PW0 data covers exactly the image (without decoding
        it to pixels) and matches its NonZeroPixelCount.

    Raises
    ------
    PrinterFileError
        Anything malformed; ``code`` names the part (``FILEMARK``, ``HEADER``, ``PREVIEW``,
        ``COLORTABLE``, ``LAYERDEF``, ``EXTRA``, ``MACHINE``, ``SOFTWARE``, ``MODEL``,
        ``PW0``).
    """
    try:
        return _read(bytes(data), validate_layers)
    except PrinterFileError:
        raise
    except (struct.error, ValueError, OverflowError, IndexError, UnicodeDecodeError) as exc:
        # Every path above is checked explicitly; this is the backstop the fuzz tests guard.
        raise PrinterFileError(f"malformed file: {exc}", "FILE") from None


@dataclass(frozen=True)
class _Header:
    floats: list[float]
    resolution_x: int
    resolution_y: int
    per_layer: bool
    print_time: int


@dataclass(frozen=True)
class _Machine:
    name: str = ""
    display_width: float = 0.0
    display_height: float = 0.0
    machine_z: float = 0.0


def _read_filemark(r: _Reader) -> tuple[int, dict[str, int]]:
    data = r.data
    if len(data) < 48 or not data.startswith(MARK) or data[8:12] != b"\0\0\0\0":
        raise PrinterFileError("not an Anycubic file (no ANYCUBIC mark)", "FILEMARK")
    _mark, version, tables = r.unpack(FILEMARK, 0, "FILEMARK")
    assert isinstance(version, int) and isinstance(tables, int)
    if version not in VERSIONS:
        raise PrinterFileError(f"file version {version} not supported (use {VERSIONS})", "FILEMARK")
    if tables != TABLES[version]:
        raise PrinterFileError(
            f"version {version} needs {TABLES[version]} tables, file says {tables}", "FILEMARK"
        )
    names = table_order(version)
    raw = r.unpack(f"<{len(names)}I", FILEMARK.size, "FILEMARK")
    addresses = {n: int(a) for n, a in zip(names, raw, strict=True)}  # type: ignore[call-overload]
    for n, a in addresses.items():
        if a >= len(data) and not (n == "extra" and version == 515):
            raise PrinterFileError(f"{n} address {a} is beyond the file end", "FILEMARK")
    return version, addresses


def _read_header(r: _Reader, address: int, version: int) -> _Header:
    length = r.table(address, "HEADER")
    if length != HEADER_LENGTH[version]:
        raise PrinterFileError(
            f"HEADER length {length}, expected {HEADER_LENGTH[version]}", "HEADER"
        )
    values = r.unpack(HEADER, address + TABLE_PREFIX.size, "HEADER")
    floats = _finite(values[:10], "HEADER")
    res_x, res_y = int(values[11]), int(values[12])  # type: ignore[call-overload]
    if not (
        0 < res_x <= MAX_RESOLUTION and 0 < res_y <= MAX_RESOLUTION and res_x * res_y <= MAX_PIXELS
    ):
        raise PrinterFileError(f"resolution {res_x} × {res_y} out of range", "HEADER")
    return _Header(floats, res_x, res_y, bool(values[16]), int(values[17]))  # type: ignore[call-overload]


def _check_preview(r: _Reader, address: int) -> None:
    size = r.table(address, "PREVIEW")
    pw, _x, ph = r.unpack(PREVIEW, address + TABLE_PREFIX.size, "PREVIEW")
    assert isinstance(pw, int) and isinstance(ph, int)
    if pw > 4096 or ph > 4096 or size != 28 + pw * ph * 2:
        raise PrinterFileError(f"PREVIEW {pw} × {ph} does not fit length {size}", "PREVIEW")
    if address + size > len(r.data):
        raise PrinterFileError("PREVIEW runs past the end of the file", "PREVIEW")


def _check_color_table(r: _Reader, address: int) -> None:
    _full, grey_count = r.unpack(COLOR_TABLE, address, "COLORTABLE")
    assert isinstance(grey_count, int)
    if grey_count > 256:
        raise PrinterFileError(f"colour table with {grey_count} greys", "COLORTABLE")
    r.unpack(f"<{grey_count}BI", address + COLOR_TABLE.size, "COLORTABLE")


def _check_extra(r: _Reader, address: int) -> None:
    r.table(address, "EXTRA")
    r.unpack(EXTRA, address + TABLE_PREFIX.size, "EXTRA")


def _read_machine(r: _Reader, address: int) -> _Machine:
    if r.table(address, "MACHINE") != 156:
        raise PrinterFileError("MACHINE table length is not 156", "MACHINE")
    values = r.unpack(MACHINE, address + TABLE_PREFIX.size, "MACHINE")
    image_format = _text(values[1])
    if image_format.lower() != "pw0img":
        raise PrinterFileError(f"layer format {image_format!r} is not pw0Img", "MACHINE")
    display_w, display_h, machine_z = _finite(values[4:7], "MACHINE")
    return _Machine(_text(values[0]), display_w, display_h, machine_z)


def _read_software(r: _Reader, address: int) -> str:
    name, length, _strings = r.unpack(SOFTWARE, address, "SOFTWARE")
    if length != 164:
        raise PrinterFileError(f"SOFTWARE length {length}, expected 164", "SOFTWARE")
    return _text(name)


def _check_model(r: _Reader, address: int) -> None:
    r.table(address, "MODEL")
    r.unpack(MODEL, address + TABLE_PREFIX.size, "MODEL")


def _read_layers(
    r: _Reader, address: int, header: _Header, validate_layers: bool, warnings: list[str]
) -> list[LayerRecord]:
    data = r.data
    length = r.table(address, "LAYERDEF")
    (count,) = r.unpack(LAYER_COUNT, address + TABLE_PREFIX.size, "LAYERDEF")
    assert isinstance(count, int)
    if not 1 <= count <= MAX_LAYERS or length != LAYER_COUNT.size + LAYER_RECORD.size * count:
        raise PrinterFileError(f"{count} layers do not fit table length {length}", "LAYERDEF")
    first_record = address + TABLE_PREFIX.size + LAYER_COUNT.size
    layers = []
    checked: dict[tuple[int, int], int] = {}
    referenced = 0
    for i in range(count):
        rec = r.unpack(LAYER_RECORD, first_record + LAYER_RECORD.size * i, "LAYERDEF")
        data_address, size = int(rec[0]), int(rec[1])  # type: ignore[call-overload]
        lift_h, lift_s, exposure, height = _finite(rec[2:6], "LAYERDEF")
        if data_address + size > len(data) or size == 0:
            raise PrinterFileError(
                f"layer {i} data {data_address}+{size} is outside the file", "LAYERDEF"
            )
        if exposure < 0 or height < 0:
            raise PrinterFileError(f"layer {i} has a negative exposure or height", "LAYERDEF")
        layer = LayerRecord(data_address, size, lift_h, lift_s, exposure, height, int(rec[6]))  # type: ignore[call-overload]
        referenced += size
        if referenced > 4 * len(data):
            # Layers may share data, but not thousands of times over: that is a file made to
            # keep a reader busy, not a print job.
            raise PrinterFileError(
                "layer data is referenced far more often than it exists", "LAYERDEF"
            )
        if validate_layers:
            key = (data_address, size)
            if key not in checked:
                runs = pw0_runs(
                    data[data_address : data_address + size],
                    header.resolution_x,
                    header.resolution_y,
                    tolerant=True,
                )
                checked[key] = runs.lit
                # UVtools' decoder accepts these too; a printer may not: say so.
                warnings += [f"layer {i}: {problem}" for problem in runs.problems()]
            lit = checked[key]
            if lit != layer.non_zero_pixels:
                raise PrinterFileError(
                    f"layer {i}: {lit} lit pixels, LAYERDEF says {layer.non_zero_pixels}", "PW0"
                )
        layers.append(layer)
    return layers


def _read(data: bytes, validate_layers: bool) -> PhotonFile:
    r = _Reader(data)
    version, addresses = _read_filemark(r)
    header = _read_header(r, addresses["header"], version)
    if addresses["preview"]:
        _check_preview(r, addresses["preview"])
    if addresses["colortable"]:
        _check_color_table(r, addresses["colortable"])
    machine = _Machine()
    if version >= 516:
        if addresses["extra"]:
            _check_extra(r, addresses["extra"])
        if addresses["machine"]:
            machine = _read_machine(r, addresses["machine"])
    software = ""
    if version >= 517:
        if addresses["software"]:
            software = _read_software(r, addresses["software"])
        if addresses["model"]:
            _check_model(r, addresses["model"])
    warnings: list[str] = []
    layers = _read_layers(r, addresses["layerdef"], header, validate_layers, warnings)
    end = max(layer.data_address + layer.data_length for layer in layers)
    if end < len(data) and end >= max(addresses.values()):
        warnings.append(f"{len(data) - end} bytes after the last layer's data")
    for warning in warnings:
        logger.warning("[printer] job file: %s", warning)
    floats = header.floats
    settings = {
        "exposure_time": floats[2],
        "bottom_exposure_time": floats[4],
        "bottom_layers": floats[5],
        "layer_height": floats[1],
        "lift_height": floats[6],
        "lift_speed": floats[7],
        "retract_speed": floats[8],
        "wait_before_cure": floats[3],
    }
    for i, layer in enumerate(layers):
        settings[f"layer {i} exposure_time"] = layer.exposure_time
        settings[f"layer {i} layer_height"] = layer.layer_height
        settings[f"layer {i} lift_height"] = layer.lift_height
        settings[f"layer {i} lift_speed"] = layer.lift_speed
    check_plausible(settings)

    return PhotonFile(
        version=version,
        machine_name=machine.name,
        resolution_x=header.resolution_x,
        resolution_y=header.resolution_y,
        pixel_size_um=floats[0],
        display_width=machine.display_width,
        display_height=machine.display_height,
        machine_z=machine.machine_z,
        exposure_time=floats[2],
        bottom_exposure_time=floats[4],
        bottom_layers=floats[5],
        layer_height=floats[1],
        lift_height=floats[6],
        lift_speed=floats[7],
        retract_speed=floats[8],
        wait_before_cure=floats[3],
        per_layer_settings=header.per_layer,
        print_time=header.print_time,
        software=software,
        layers=layers,
        addresses=addresses,
        data=data,
        warnings=warnings,
    )
