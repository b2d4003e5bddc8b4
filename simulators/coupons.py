"""What a technician would read off the calipers during a dry run.

Per-specimen coupon dimensions through the Table 1 steps, drawn with a seed around the
paper's Table 1 and Table 2 (pmt-paper-facts.md): step 1 from the measured means and
SDs, the swelling ratio 1.70, the step 3–5 changes relative to the swollen size, and the
shrinkage ratios 0.963 (irr) and 0.644 (non). Ratios scatter by ~1 % per specimen, so a
batch of dry runs reproduces Table 2 within the paper's precision.

Used by the dry run's scripted operator; never by runtime code.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Table 1 step 1 means and SDs, mm.
INITIAL = {"irr": (20.3, 0.4), "non": (19.8, 0.5)}
THICKNESS = (0.33, 0.02)
SWELLING = 1.70
#: Size relative to the swollen size (step 2) at steps 3, 4, 5 (Table 1 means).
RELATIVE = {
    3: {"irr": 34.3 / 34.3},
    4: {"irr": 33.6 / 34.3},
    5: {"irr": 36.5 / 34.3, "non": 37.3 / 33.8},
}
SHRINKAGE = {"irr": 0.963, "non": 0.644}
RATIO_SCATTER = 0.01
READING_NOISE = 0.02
"""Caliper reading noise, mm (one SD)."""


@dataclass
class CouponModel:
    """One specimen's true dimensions; :meth:`read` adds caliper noise.

    Parameters
    ----------
    seed
        Seed of the specimen's draws and of its reading noise.
    """

    seed: int = 0
    sizes: dict[tuple[int, str], float] = field(init=False)
    thickness: float = field(init=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        self._noise = np.random.default_rng(self.seed + 1_000_003)
        self.sizes = {}
        for region in ("irr", "non"):
            mean, sd = INITIAL[region]
            l1 = float(rng.normal(mean, sd))
            l2 = l1 * SWELLING * float(rng.normal(1.0, RATIO_SCATTER))
            self.sizes[(1, region)], self.sizes[(2, region)] = l1, l2
            for step, by_region in RELATIVE.items():
                if region in by_region:
                    self.sizes[(step, region)] = (
                        l2 * by_region[region] * float(rng.normal(1.0, RATIO_SCATTER / 2))
                    )
            self.sizes[(6, region)] = l2 * SHRINKAGE[region] * float(rng.normal(1.0, RATIO_SCATTER))
        self.thickness = float(rng.normal(*THICKNESS))

    def shrinkage(self, region: str) -> float:
        """The specimen's true shrinkage ratio of ``region`` (``irr`` rod, ``non`` membrane):
        dried size over swollen size, Table 1 step 6 over step 2 (dimensionless)."""
        return self.sizes[(6, region)] / self.sizes[(2, region)]

    def read(self, step: int, quantity: str, region: str) -> float:
        """Return a caliper reading in mm of ``quantity`` at Table 1 ``step``."""
        if quantity == "thickness":
            return round(self.thickness + float(self._noise.normal(0, 0.005)), 3)
        true = self.sizes[(step, region)]
        return round(true + float(self._noise.normal(0.0, READING_NOISE)), 2)
