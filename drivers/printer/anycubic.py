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
from pmt_lab.drivers.printer.profiles import PrinterProfile
from pmt_lab.drivers.printer.pw0 import decode_pw0, encode_pw0, pw0_runs
from pmt_lab.errors import BadInputError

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


def _check_job(
    profile: PrinterProfile,
    layers: Sequence[PhotonLayer],
    version: int,
    retract_speed: float,
    wait_before_cure: float,
    bottom_layers: int,
) -> None:
    """Reject what the printer would not accept, naming field, value and allowed range."""
    if version not in VERSIONS:
        raise _bad(f"version = {version!r}: allowed {', '.join(map(str, VERSIONS))}")
    if not layers:
        raise _bad("layers: at least one layer is needed")
    if len(layers) > MAX_LAYERS:
        raise _bad(f"{len(layers)} layers: at most {MAX_LAYERS}")
    if not isinstance(bottom_layers, int) or not 1 <= bottom_layers <= len(layers):
        raise _bad(f"bottom_layers = {bottom_layers!r}: allowed 1–{len(layers)}")
    _check_number("retract_speed", retract_speed, 0.1, 100.0, "mm/s")
    _check_number("wait_before_cure", wait_before_cure, 0.0, 600.0, "s")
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
        outside the profile's :class:`~pmt_lab.drivers.printer.profiles.ExposureLimits`,
        an unknown version, …); the message names the field, the value and the range.
    """
    version = profile.file_version if version is None else version
    _check_job(profile, layers, version, retract_speed, wait_before_cure, bottom_layers)
    first = layers[0]
    normal = layers[min(bottom_layers, len(layers) - 1)]  # first normal layer (or the last)
    encoded = [encode_pw0(layer.image) for layer in layers]
    lit = [stored_lit_pixels(layer.image) for layer in layers]
    print_time = int(round(sum(layer.exposure_time + wait_before_cure for layer in layers)))
    per_layer = needs_per_layer_settings(layers, bottom_layers)

    mark_size = {515: 48, 516: 52, 517: 56}[version]
    out = bytearray(mark_size)
    header_address = len(out)
    header = struct.pack(
        "<10f3I2f4s4I",
        profile.pixel_size_um,
        normal.layer_height,
        normal.exposure_time,
        wait_before_cure,
        first.exposure_time,
        float(bottom_layers),
        normal.lift_height,  # the HEADER's lift is the normal layers' (bottom: EXTRA)
        normal.lift_speed,
        retract_speed,
        0.0,  # volume in ml
        1,  # anti-aliasing
        profile.resolution_x,
        profile.resolution_y,
        0.0,  # weight in g
        0.0,  # price
        b"$\0\0\0",
        # Per-layer settings only when layers really differ: UVtools never sets the flag
        # for Anycubic files by default (prints stopping after the first layer).
        int(per_layer),
        print_time,
        0,  # transition layer count
        0,  # transition layer type
    )
    if version >= 516:
        header += struct.pack("<I", 0)  # basic (not TSMC) mode
    if version >= 517:
        header += struct.pack("<HHI", 0, 0, 0)  # grey, blur level, resin type
    out += _name("HEADER") + struct.pack("<I", len(header)) + header

    preview_address = len(out)
    pixels = preview_rgb565(first.image)
    w, h = PREVIEW_SIZE
    out += _name("PREVIEW") + struct.pack("<I", 28 + len(pixels))
    out += struct.pack("<I4sI", w, b"x\0\0\0", h) + pixels

    color_address = len(out)
    out += struct.pack("<II", 0, 16) + b"\xff" * 16 + struct.pack("<I", 0)

    layerdef_address = len(out)
    layerdef_length = 4 + 32 * len(layers)
    out += bytes(16 + layerdef_length)  # filled in once the data addresses are known
    image_address = len(out)
    extra_address = machine_address = software_address = model_address = 0
    if version == 515:
        extra_address = image_address  # UVtools writes it so; there is no EXTRA table
    if version >= 516:
        extra_address = len(out)
        lift = (first.lift_height, first.lift_speed, retract_speed, 0.0, first.lift_speed)
        normal_lift = (normal.lift_height, normal.lift_speed, retract_speed, 0.0)
        out += _name("EXTRA") + struct.pack("<I", 24)
        out += struct.pack("<I6f", 2, *lift, retract_speed)
        out += struct.pack("<I6f", 2, *normal_lift, normal.lift_speed, retract_speed)
        machine_address = len(out)
        out += _name("MACHINE") + struct.pack("<I", 156)
        out += _name(profile.machine_name, 96) + _name("pw0Img", 16)
        out += struct.pack(
            "<II3fII",
            16,
            7 if version >= 517 else 1,
            profile.display_width,
            profile.display_height,
            profile.machine_z,
            MAX_FILE_VERSION.get(profile.file_format, version),
            MACHINE_BACKGROUND,
        )
    if version >= 517:
        software_address = len(out)
        out += _name("pmt-lab", 32) + struct.pack("<I", 164) + _name(__version__, 32)
        out += _name(f"{platform.system().lower()}-{platform.machine()}", 64)
        out += _name("3.3-CoreProfile", 32)
        model_address = len(out)
        min_x, min_y, max_x, max_y = _bounding_box_mm(layers, profile)
        height = sum(layer.layer_height for layer in layers)
        out += _name("MODEL") + struct.pack("<I", 48)
        out += struct.pack("<6fIf", min_x, min_y, 0.0, max_x, max_y, height, 0, 0.0)
    image_address = len(out)

    records = bytearray()
    for layer, rle, count in zip(layers, encoded, lit, strict=True):
        records += struct.pack(
            "<II4fII",
            len(out),
            len(rle),
            layer.lift_height,
            layer.lift_speed,
            layer.exposure_time,
            layer.layer_height,
            count,
            0,
        )
        out += rle
    layerdef = _name("LAYERDEF") + struct.pack("<II", layerdef_length, len(layers)) + records
    out[layerdef_address : layerdef_address + len(layerdef)] = layerdef

    addresses = [header_address, software_address, preview_address, color_address]
    addresses += [layerdef_address, extra_address]
    if version >= 516:
        addresses.append(machine_address)
    addresses.append(image_address)
    if version >= 517:
        addresses.append(model_address)
    mark = _name("ANYCUBIC") + struct.pack(
        f"<II{len(addresses)}I", version, TABLES[version], *addresses
    )
    out[:mark_size] = mark
    return bytes(out)


# --------------------------------------------------------------------------- reading


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def unpack(self, fmt: str, offset: int, part: str) -> tuple[object, ...]:
        size = struct.calcsize(fmt)
        if offset < 0 or offset + size > len(self.data):
            raise PrinterFileError(
                f"{part} at offset {offset} runs past the end of the file ({len(self.data)} bytes)",
                part,
            )
        return struct.unpack_from(fmt, self.data, offset)

    def name(self, offset: int, part: str, size: int = 12) -> str:
        (raw,) = self.unpack(f"{size}s", offset, part)
        assert isinstance(raw, bytes)
        return raw.split(b"\0", 1)[0].decode("utf-8", errors="replace")

    def table(self, offset: int, name: str) -> int:
        found = self.name(offset, name)
        if found != name:
            raise PrinterFileError(f"expected table {name!r} at {offset}, found {found!r}", name)
        (length,) = self.unpack("<I", offset + 12, name)
        assert isinstance(length, int)
        return length


def _finite(values: Sequence[object], part: str) -> list[float]:
    out = []
    for value in values:
        assert isinstance(value, float)
        if not np.isfinite(value):
            raise PrinterFileError(f"{part} holds a non-finite number", part)
        out.append(value)
    return out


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


def _read(data: bytes, validate_layers: bool) -> PhotonFile:
    r = _Reader(data)
    if len(data) < 48 or not data.startswith(MARK) or data[8:12] != b"\0\0\0\0":
        raise PrinterFileError("not an Anycubic file (no ANYCUBIC mark)", "FILEMARK")
    version, tables = r.unpack("<II", 12, "FILEMARK")
    assert isinstance(version, int) and isinstance(tables, int)
    if version not in VERSIONS:
        raise PrinterFileError(f"file version {version} not supported (use {VERSIONS})", "FILEMARK")
    if tables != TABLES[version]:
        raise PrinterFileError(
            f"version {version} needs {TABLES[version]} tables, file says {tables}", "FILEMARK"
        )
    names = ["header", "software", "preview", "colortable", "layerdef", "extra"]
    if version >= 516:
        names.append("machine")
    names.append("layerimage")
    if version >= 517:
        names.append("model")
    raw = r.unpack(f"<{len(names)}I", 20, "FILEMARK")
    addresses = {n: int(a) for n, a in zip(names, raw, strict=True)}  # type: ignore[call-overload]
    for n, a in addresses.items():
        if a >= len(data) and not (n == "extra" and version == 515):
            raise PrinterFileError(f"{n} address {a} is beyond the file end", "FILEMARK")

    length = r.table(addresses["header"], "HEADER")
    if length != HEADER_LENGTH[version]:
        raise PrinterFileError(
            f"HEADER length {length}, expected {HEADER_LENGTH[version]}", "HEADER"
        )
    values = r.unpack("<10f3I2f4s4I", addresses["header"] + 16, "HEADER")
    floats = _finite(values[:10], "HEADER")
    res_x, res_y = int(values[11]), int(values[12])  # type: ignore[call-overload]
    if not (
        0 < res_x <= MAX_RESOLUTION and 0 < res_y <= MAX_RESOLUTION and res_x * res_y <= MAX_PIXELS
    ):
        raise PrinterFileError(f"resolution {res_x} × {res_y} out of range", "HEADER")
    per_layer = bool(values[16])
    print_time = int(values[17])  # type: ignore[call-overload]

    if addresses["preview"]:
        size = r.table(addresses["preview"], "PREVIEW")
        pw, _x, ph = r.unpack("<I4sI", addresses["preview"] + 16, "PREVIEW")
        assert isinstance(pw, int) and isinstance(ph, int)
        if pw > 4096 or ph > 4096 or size != 28 + pw * ph * 2:
            raise PrinterFileError(f"PREVIEW {pw} × {ph} does not fit length {size}", "PREVIEW")
        if addresses["preview"] + size > len(data):
            raise PrinterFileError("PREVIEW runs past the end of the file", "PREVIEW")

    if addresses["colortable"]:
        _full, grey_count = r.unpack("<II", addresses["colortable"], "COLORTABLE")
        assert isinstance(grey_count, int)
        if grey_count > 256:
            raise PrinterFileError(f"colour table with {grey_count} greys", "COLORTABLE")
        r.unpack(f"<{grey_count}BI", addresses["colortable"] + 8, "COLORTABLE")

    display_w = display_h = machine_z = 0.0
    machine_name = ""
    if version >= 516:
        if addresses["extra"]:
            r.table(addresses["extra"], "EXTRA")
            r.unpack("<I6fI6f", addresses["extra"] + 16, "EXTRA")
        if addresses["machine"]:
            if r.table(addresses["machine"], "MACHINE") != 156:
                raise PrinterFileError("MACHINE table length is not 156", "MACHINE")
            machine_name = r.name(addresses["machine"] + 16, "MACHINE", 96)
            image_format = r.name(addresses["machine"] + 112, "MACHINE", 16)
            if image_format.lower() != "pw0img":
                raise PrinterFileError(f"layer format {image_format!r} is not pw0Img", "MACHINE")
            mvalues = r.unpack("<II3fII", addresses["machine"] + 128, "MACHINE")
            display_w, display_h, machine_z = _finite(mvalues[2:5], "MACHINE")
    software = ""
    if version >= 517:
        if addresses["software"]:
            software = r.name(addresses["software"], "SOFTWARE", 32)
            (slen,) = r.unpack("<I", addresses["software"] + 32, "SOFTWARE")
            if slen != 164:
                raise PrinterFileError(f"SOFTWARE length {slen}, expected 164", "SOFTWARE")
            r.unpack("<128s", addresses["software"] + 36, "SOFTWARE")
        if addresses["model"]:
            r.table(addresses["model"], "MODEL")
            r.unpack("<6fIf", addresses["model"] + 16, "MODEL")

    length = r.table(addresses["layerdef"], "LAYERDEF")
    (count,) = r.unpack("<I", addresses["layerdef"] + 16, "LAYERDEF")
    assert isinstance(count, int)
    if not 1 <= count <= MAX_LAYERS or length != 4 + 32 * count:
        raise PrinterFileError(f"{count} layers do not fit table length {length}", "LAYERDEF")
    layers = []
    checked: dict[tuple[int, int], int] = {}
    warnings: list[str] = []
    referenced = 0
    for i in range(count):
        rec = r.unpack("<II4fII", addresses["layerdef"] + 20 + 32 * i, "LAYERDEF")
        address, size = int(rec[0]), int(rec[1])  # type: ignore[call-overload]
        lift_h, lift_s, exposure, height = _finite(rec[2:6], "LAYERDEF")
        if address + size > len(data) or size == 0:
            raise PrinterFileError(
                f"layer {i} data {address}+{size} is outside the file", "LAYERDEF"
            )
        if exposure < 0 or height < 0:
            raise PrinterFileError(f"layer {i} has a negative exposure or height", "LAYERDEF")
        layer = LayerRecord(address, size, lift_h, lift_s, exposure, height, int(rec[6]))  # type: ignore[call-overload]
        referenced += size
        if referenced > 4 * len(data):
            # Layers may share data, but not thousands of times over: that is a file made to
            # keep a reader busy, not a print job.
            raise PrinterFileError(
                "layer data is referenced far more often than it exists", "LAYERDEF"
            )
        if validate_layers:
            key = (address, size)
            if key not in checked:
                runs = pw0_runs(data[address : address + size], res_x, res_y, tolerant=True)
                checked[key] = runs.lit
                # UVtools' decoder accepts these too; a printer may not: say so.
                warnings += [f"layer {i}: {problem}" for problem in runs.problems()]
            lit = checked[key]
            if lit != layer.non_zero_pixels:
                raise PrinterFileError(
                    f"layer {i}: {lit} lit pixels, LAYERDEF says {layer.non_zero_pixels}", "PW0"
                )
        layers.append(layer)
    end = max(layer.data_address + layer.data_length for layer in layers)
    if end < len(data) and end >= max(addresses.values()):
        warnings.append(f"{len(data) - end} bytes after the last layer's data")
    for warning in warnings:
        logger.warning("[printer] job file: %s", warning)

    return PhotonFile(
        version=version,
        machine_name=machine_name,
        resolution_x=res_x,
        resolution_y=res_y,
        pixel_size_um=floats[0],
        display_width=display_w,
        display_height=display_h,
        machine_z=machine_z,
        exposure_time=floats[2],
        bottom_exposure_time=floats[4],
        bottom_layers=floats[5],
        layer_height=floats[1],
        lift_height=floats[6],
        lift_speed=floats[7],
        retract_speed=floats[8],
        wait_before_cure=floats[3],
        per_layer_settings=per_layer,
        print_time=print_time,
        software=software,
        layers=layers,
        addresses=addresses,
        data=data,
        warnings=warnings,
    )
