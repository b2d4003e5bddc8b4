"""PW0 encode/decode of a full Photon Mono 2 layer (4096 × 2560) and the whole job writer.

Goal (issue 3): ≤ 20 ms each for encode and decode of a binary layer. The layer is a
crease-pattern-like bitmap: a grid of 0.2 mm rods every 1.4 mm in both directions plus the
calibration pattern, i.e. hundreds of thousands of runs, not a trivially empty frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from pmt_lab.drivers.printer.anycubic import PhotonLayer, read_photon, write_photon
from pmt_lab.drivers.printer.calibration import calibration_pattern
from pmt_lab.drivers.printer.pw0 import decode_pw0, encode_pw0
from pmt_lab.printers import get_profile


def _best(fn: Callable[[], object], repeat: int = 15) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best * 1000.0


def main() -> list[tuple[str, float, str]]:
    """Return (what, value, unit) rows."""
    profile = get_profile("photon-mono-2")
    layer = np.zeros(profile.shape, dtype=np.uint8)
    layer[:, np.arange(profile.resolution_x) % 40 < 6] = 255
    layer[np.arange(profile.resolution_y) % 40 < 6, :] = 255
    layer[calibration_pattern(profile).design] = 0
    rle = encode_pw0(layer)
    assert np.array_equal(decode_pw0(rle, *profile.shape[::-1]), layer)
    grey = (np.random.default_rng(0).integers(0, 16, (256, 4096)) * 17).astype(np.uint8)
    grey_rle = encode_pw0(grey)
    job = write_photon(profile, [PhotonLayer(layer, 85.0)])
    return [
        ("runs in the 4096x2560 test layer", len(rle) / 2, "runs"),
        ("PW0 encode 4096x2560 binary layer (best of 15)", _best(lambda: encode_pw0(layer)), "ms"),
        (
            "PW0 decode 4096x2560 binary layer (best of 15)",
            _best(lambda: decode_pw0(rle, 4096, 2560)),
            "ms",
        ),
        ("PW0 encode 4096x256 random 16-grey layer", _best(lambda: encode_pw0(grey), 3), "ms"),
        (
            "PW0 decode 4096x256 random 16-grey layer (pointer doubling)",
            _best(lambda: decode_pw0(grey_rle, 4096, 256), 3),
            "ms",
        ),
        (
            "write one-layer .pm3n (encode + preview + tables)",
            _best(lambda: write_photon(profile, [PhotonLayer(layer, 85.0)]), 3),
            "ms",
        ),
        ("read + validate one-layer .pm3n", _best(lambda: read_photon(job), 3), "ms"),
    ]
