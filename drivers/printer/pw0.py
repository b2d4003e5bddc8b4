"""PW0 run-length coding of Anycubic layer images ("pw0Img"), vectorised.

Pixels are taken row by row over ResX × ResY; each pixel's 4-bit code is ``value >> 4``.
Codes 0x0 (black) and 0xF (white) are 2-byte runs ``(code << 4) | (count >> 8), count & 0xFF``
with 1 ≤ count ≤ 4095; grey codes 0x1–0xE are 1-byte runs ``(code << 4) | count`` with
count ≤ 15. Longer runs are split, full chunks first. A grey code ``c`` decodes to
``(c << 4) | c``. The runs must cover exactly W × H pixels (research/hardware.md §1.3; the
layout matches UVtools' EncodePW0/DecodePW0). No per-pixel Python loop anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmt_lab.drivers.errors import PrinterFileError

BINARY_RUN_LIMIT = 0xFFF
"""Longest black/white run in one 2-byte code, in pixels."""
GREY_RUN_LIMIT = 0xF
"""Longest grey run in one 1-byte code, in pixels."""


CHUNK = 1 << 19
"""Pixels per block when looking for run boundaries: blocks that fit the CPU cache make the
scan about twice as fast as one pass over a 10 M-pixel layer."""


def _code_changes(flat: NDArray[np.uint8]) -> NDArray[np.int64]:
    """Indices ``i`` where the 4-bit code of pixel ``i + 1`` differs from pixel ``i``."""
    parts = []
    for start in range(0, flat.size - 1, CHUNK):
        codes = flat[start : start + CHUNK + 1] >> 4
        found = np.flatnonzero(codes[1:] != codes[:-1])
        if found.size:
            parts.append(found + start)
    if not parts:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate(parts).astype(np.int64, copy=False)


def encode_pw0(image: ArrayLike) -> bytes:
    """Encode a layer image.

    Parameters
    ----------
    image : (h, w) uint8
        Layer pixels, 0 = dark, 255 = exposed; rows are the printer's Y.

    Returns
    -------
    rle : bytes
        PW0 runs covering all ``h * w`` pixels.
    """
    pixels = np.asanyarray(image)
    if pixels.dtype != np.uint8:
        raise ValueError(f"image dtype = {pixels.dtype}: must be uint8")
    flat = pixels.reshape(-1)
    n = flat.size
    if n == 0:
        return b""
    changes = _code_changes(flat)
    bounds = np.zeros(changes.size + 2, dtype=np.int64)  # run i covers bounds[i]:bounds[i+1]
    bounds[1:-1] = changes
    bounds[1:-1] += 1
    bounds[-1] = n
    starts = bounds[:-1]
    lengths = (bounds[1:] - starts).astype(np.int32)
    run_codes = (flat[starts] >> 4).astype(np.int32)
    binary = (run_codes == 0) | (run_codes == 0xF)
    if bool(binary.all()):
        # Black/white layers (the station's case): every chunk is a 2-byte code.
        pieces = (lengths + (BINARY_RUN_LIMIT - 1)) // BINARY_RUN_LIMIT
        long = np.flatnonzero(pieces > 1)
        if long.size == 0:
            chunk_code, chunk_len = run_codes, lengths
        else:
            # Few runs exceed 4095 px (full rows): insert their full chunks before the
            # remainder instead of repeating every run.
            extra = pieces[long] - 1
            at = np.repeat(long, extra)
            chunk_code = np.insert(run_codes, at, np.repeat(run_codes[long], extra))
            remainder = lengths.copy()
            remainder[long] -= extra * BINARY_RUN_LIMIT
            chunk_len = np.insert(remainder, at, BINARY_RUN_LIMIT)
        out = np.empty(2 * chunk_code.size, dtype=np.uint8)  # every byte is written below
        out[0::2] = (chunk_code << 4) | (chunk_len >> 8)
        out[1::2] = chunk_len & 0xFF
        return out.tobytes()
    limit = np.where(binary, BINARY_RUN_LIMIT, GREY_RUN_LIMIT).astype(np.int32)
    pieces = (lengths + limit - 1) // limit
    chunk_code = np.repeat(run_codes, pieces)
    chunk_len = np.repeat(limit, pieces)
    last = np.cumsum(pieces) - 1
    chunk_len[last] = lengths - (pieces - 1) * limit
    two = (chunk_code == 0) | (chunk_code == 0xF)
    sizes = np.where(two, 2, 1)
    offsets = np.cumsum(sizes) - sizes
    out = np.zeros(int(sizes.sum()), dtype=np.uint8)
    out[offsets[two]] = (chunk_code[two] << 4) | (chunk_len[two] >> 8)
    out[offsets[two] + 1] = chunk_len[two] & 0xFF
    out[offsets[~two]] = (chunk_code[~two] << 4) | chunk_len[~two]
    return out.tobytes()


def _run_heads(data: NDArray[np.uint8]) -> tuple[NDArray[np.int64] | None, bool]:
    """Positions of the run headers, following the chain of 1- and 2-byte runs from 0
    (``None`` when every run is a 2-byte run: the headers are then the even positions),
    and whether the data ends inside a 2-byte run (its header is the last byte)."""
    n = data.size
    code = data >> 4
    two = (code == 0) | (code == 0xF)
    if n % 2 == 0 and bool(two[::2].all()):
        return None, False
    # General case (grey runs): pointer doubling over "next header" links, O(n log n).
    jump = np.arange(n + 2, dtype=np.int64)
    jump[:n] = np.minimum(np.arange(n) + np.where(two, 2, 1), n + 1)
    on = np.zeros(n + 2, dtype=bool)
    on[0] = True
    reach = 1
    while reach < n + 2:
        on[jump[on]] = True
        jump = jump[jump]
        reach *= 2
    return np.flatnonzero(on[:n]).astype(np.int64), bool(on[n + 1])


@dataclass(frozen=True)
class Pw0Runs:
    """The runs of one layer's PW0 data, checked against the image size.

    Attributes
    ----------
    code, count : (k,) int32
        4-bit code and pixel count of every run that covers the image.
    trailing_bytes
        Bytes after the run that completes the image (ignored, as UVtools ignores them).
    cut_run
        True when the data ended inside a 2-byte run that was needed for the image; its
        colour then fills the rest of the image, as UVtools' decoder does.
    """

    code: NDArray[np.int32]
    count: NDArray[np.int32]
    trailing_bytes: int = 0
    cut_run: bool = False

    @property
    def lit(self) -> int:
        """Pixels with a non-zero code."""
        return int(self.count[self.code != 0].sum(dtype=np.int64))

    def problems(self) -> list[str]:
        """What a tolerant read had to overlook, in words (empty when nothing)."""
        found = []
        if self.trailing_bytes:
            found.append(f"{self.trailing_bytes} bytes after the runs that complete the image")
        if self.cut_run:
            found.append("the last run is cut short; its colour fills the rest of the image")
        return found


def pw0_runs(
    rle: bytes | bytearray | memoryview, width: int, height: int, *, tolerant: bool = False
) -> Pw0Runs:
    """Split ``rle`` into runs and check that they cover exactly ``width × height`` pixels.

    Parameters
    ----------
    rle
        One layer's PW0 bytes.
    width, height
        Image size in pixels.
    tolerant
        Accept what UVtools' decoder accepts: bytes after the run that completes the
        image, and data that ends inside a 2-byte run (the run then fills the rest of the
        image). The result says what was overlooked (:meth:`Pw0Runs.problems`).

    Raises
    ------
    PrinterFileError
        Code ``PW0``: the runs end short or overrun the image (and, when not
        ``tolerant``, the data ends mid-run or goes on after the image).
    """
    data = np.frombuffer(rle, dtype=np.uint8)
    expected = width * height
    if data.size == 0:
        raise PrinterFileError(
            f"PW0 image ended short: runs cover 0 pixels, expected {width} × {height}", "PW0"
        )
    heads, cut = _run_heads(data)
    if cut and not tolerant:
        raise PrinterFileError("PW0 data ends inside a 2-byte run", "PW0")
    if heads is None:
        # Black/white only: even bytes are headers, odd bytes the low count bits.
        head = data[0::2].astype(np.int32)
        code, count = head >> 4, ((head & 0xF) << 8) | data[1::2]
        starts = np.arange(0, data.size, 2, dtype=np.int64)
    else:
        head = data[heads].astype(np.int32)
        code = head >> 4
        two = (code == 0) | (code == 0xF)
        second = data[np.minimum(heads + 1, data.size - 1)].astype(np.int32)
        count = np.where(two, ((head & 0xF) << 8) | second, head & 0xF).astype(np.int32)
        starts = heads
    ends = np.cumsum(count, dtype=np.int64)
    filled, cut_after = False, 0
    if cut:
        before = int(ends[-2]) if ends.size > 1 else 0
        if before < expected:
            # The cut run fills whatever the runs before it leave, as in UVtools.
            count[-1] = expected - before
            ends[-1] = expected
            filled = True
        else:
            # The image was complete before the cut run began: it is a trailing byte.
            code, count, ends, starts = code[:-1], count[:-1], ends[:-1], starts[:-1]
            cut_after = 1
    total = int(ends[-1])
    if total == expected:
        return Pw0Runs(code, count, cut_after, filled)
    if total < expected:
        raise PrinterFileError(
            f"PW0 image ended short: runs cover {total} pixels, expected {width} × {height}",
            "PW0",
        )
    last = int(np.searchsorted(ends, expected))  # the first run that reaches the last pixel
    if not tolerant or int(ends[last]) != expected:
        raise PrinterFileError(
            f"PW0 image ran off the end: runs cover {total} pixels, expected {width} × {height}",
            "PW0",
        )
    trailing = int(data.size - starts[last + 1])
    return Pw0Runs(code[: last + 1], count[: last + 1], trailing, filled)


def count_pw0(
    rle: bytes | bytearray | memoryview, width: int, height: int, *, tolerant: bool = False
) -> int:
    """Check that ``rle`` covers exactly ``width × height`` pixels; return the number of
    non-zero pixels (without allocating the image). ``tolerant`` as in :func:`pw0_runs`.

    Raises
    ------
    PrinterFileError
        Code ``PW0``: the runs end short, overrun the image, or end mid-run.
    """
    return pw0_runs(rle, width, height, tolerant=tolerant).lit


def decode_pw0(
    rle: bytes | bytearray | memoryview, width: int, height: int, *, tolerant: bool = False
) -> NDArray[np.uint8]:
    """Decode a layer image (``tolerant`` as in :func:`pw0_runs`).

    Returns
    -------
    image : (height, width) uint8

    Raises
    ------
    PrinterFileError
        Code ``PW0``: the runs do not cover exactly ``width × height`` pixels.
    """
    runs = pw0_runs(rle, width, height, tolerant=tolerant)
    code, count = runs.code, runs.count
    value = np.where(code == 0xF, 0xFF, (code << 4) | code).astype(np.uint8)
    return np.repeat(value, count).reshape(height, width)
