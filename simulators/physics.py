"""Physical models behind the simulators: a swelling film's mass, a balance's settling,
an LED's warm-up and drift.

Units: mm, s, g, mW/cm², A, °C. Parameters carry their source; values marked *assumed* are
plausible choices, not measurements, and belong to the station's calibration once real
data exists.

Swelling mass
-------------
A parent film (EA : tBA ≈ 44 : 56, 20 × 20 × 0.33 mm coupon; paper steps 1–2, Table 1)
immersed in the second monomer (MMA : TEGDMA ≈ 41 : 59) swells isotropically to a linear
ratio of 1.70 (paper Table 2), i.e. a volume ratio 1.70³ ≈ 4.91. The imbibed monomer mass is
``(4.91 − 1) · V_dry · ρ_monomer``. Uptake follows Fickian diffusion into a plane sheet of
thickness ``l`` exposed on both faces (Crank, *The Mathematics of Diffusion*, eq. 4.18):

    M(t) / M∞ = 1 − Σₙ 8 / ((2n+1)² π²) · exp(−D (2n+1)² π² t / l²)

with D chosen so that the slowest mode's time constant ``l² / (π² D)`` is 2 h (*assumed*),
which puts the mass within 0.3 % of equilibrium after 12 h — consistent with the paper's
"≥ 12 h, until constant mass".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

MMA_DENSITY = 0.94
"""g/cm³ at 20 °C (MMA data sheets)."""
TEGDMA_DENSITY = 1.07
"""g/cm³ at 25 °C (TEGDMA data sheets)."""
PARENT_DENSITY = 1.05
"""g/cm³ of the cross-linked EA/tBA network (*assumed*: between PtBA ≈ 1.00 and PEA ≈ 1.12)."""


def monomer_density(mma_fraction: float = 0.41) -> float:
    """Density in g/cm³ of an MMA/TEGDMA mix with ``mma_fraction`` by weight (ideal mixing)."""
    return 1.0 / (mma_fraction / MMA_DENSITY + (1.0 - mma_fraction) / TEGDMA_DENSITY)


@dataclass(frozen=True)
class SwellingFilm:
    """A parent-film coupon taking up monomer.

    Attributes
    ----------
    width, length, thickness
        Dry coupon size in mm (paper: 20 × 20 mm cut, 0.33 mm measured).
    linear_swelling_ratio
        Equilibrium swollen / dry length (paper Table 2: 1.70).
    time_constant
        Slowest diffusion mode ``l² / (π² D)`` in s (*assumed* 2 h).
    immersed_at
        Clock time in s when the coupon went into the monomer.
    """

    width: float = 20.0
    length: float = 20.0
    thickness: float = 0.33
    linear_swelling_ratio: float = 1.70
    time_constant: float = 7200.0
    immersed_at: float = 0.0

    @property
    def dry_volume(self) -> float:
        """Dry volume in cm³."""
        return self.width * self.length * self.thickness / 1000.0

    @property
    def dry_mass(self) -> float:
        """Dry mass in g."""
        return self.dry_volume * PARENT_DENSITY

    @property
    def volume_ratio(self) -> float:
        """Equilibrium swollen / dry volume (isotropic: the cube of the linear ratio)."""
        return self.linear_swelling_ratio**3

    @property
    def equilibrium_mass(self) -> float:
        """Mass in g at swelling equilibrium."""
        uptake = (self.volume_ratio - 1.0) * self.dry_volume * monomer_density()
        return self.dry_mass + uptake

    @property
    def diffusivity(self) -> float:
        """Monomer diffusivity in mm²/s implied by :attr:`time_constant`."""
        return self.thickness**2 / (math.pi**2 * self.time_constant)

    def uptake_fraction(self, t: ArrayLike) -> NDArray[np.float64]:
        """Fraction M(t)/M∞ of the equilibrium uptake at clock time(s) ``t`` in s.

        Parameters
        ----------
        t : (n,) float or scalar
            Clock times in s; times before immersion give 0.

        Returns
        -------
        fraction : (n,) float
            Values in [0, 1].
        """
        elapsed = np.clip(np.asanyarray(t, dtype=np.float64) - self.immersed_at, 0.0, None)
        flat = elapsed.ravel()
        # Dimensionless time D t / l²; the short-time solution 4 √(x/π) is exact to < 1e-6
        # below x = 0.01, where the long-time series would need hundreds of terms.
        x = flat / (math.pi**2 * self.time_constant)
        odd = 2.0 * np.arange(8, dtype=np.float64) + 1.0
        terms = (8.0 / (odd**2 * math.pi**2))[:, None] * np.exp(
            -np.outer(odd**2, np.maximum(x, 0.01)) * math.pi**2
        )
        long_time = 1.0 - terms.sum(axis=0)
        fraction = np.where(x < 0.01, 4.0 * np.sqrt(x / math.pi), long_time)
        return np.clip(fraction, 0.0, 1.0).reshape(elapsed.shape)

    def mass(self, t: float) -> float:
        """Mass in g at clock time ``t`` in s."""
        fraction = float(self.uptake_fraction(t))
        return self.dry_mass + fraction * (self.equilibrium_mass - self.dry_mass)


@dataclass(frozen=True)
class Settling:
    """A balance's response after a load is placed: a damped oscillation of the display.

    Attributes
    ----------
    amplitude
        Initial display error in g (*assumed* 10 mg for a hand-placed film).
    time_constant
        Decay time in s (*assumed* 0.8 s, an analytical balance with a draft shield).
    frequency
        Oscillation frequency in Hz (*assumed* 1.5 Hz).
    """

    amplitude: float = 0.010
    time_constant: float = 0.8
    frequency: float = 1.5

    def error(self, since: float) -> float:
        """Display error in g ``since`` s after placement."""
        if since < 0:
            return 0.0
        envelope = self.amplitude * math.exp(-since / self.time_constant)
        return envelope * math.cos(2.0 * math.pi * self.frequency * since)

    def settle_time(self, band: float) -> float:
        """Seconds until the envelope stays below ``band`` g."""
        if band >= self.amplitude:
            return 0.0
        return self.time_constant * math.log(self.amplitude / band)


@dataclass(frozen=True)
class LedModel:
    """A 405 nm LED and its optics as seen at the film.

    Output is proportional to drive current (a good approximation of a mounted LED below its
    rating), falls as the junction warms after switch-on (first order, *assumed* −4 % with a
    60 s time constant, typical of LED thermal droop), and drifts slowly with age (*assumed*
    −1 %/1000 h of on-time).

    Attributes
    ----------
    irradiance_per_amp
        mW/cm² at the film per A, cold (*assumed*: 20 mW/cm² at 0.7 A).
    max_current
        Current limit in A (Thorlabs M405L4: 1.4 A max; *assumed* 1.0 A setting).
    warmup_droop, warmup_time
        Fractional output loss when warm, and its time constant in s.
    aging_per_hour
        Fractional loss per hour of on-time.
    noise
        Relative standard deviation of the instantaneous output (flicker).
    drift
        Amplitude of the slow relative drift with ambient temperature (*assumed* 0.5 %).
    """

    irradiance_per_amp: float = 20.0 / 0.7
    max_current: float = 1.0
    warmup_droop: float = 0.04
    warmup_time: float = 60.0
    aging_per_hour: float = 1e-5
    noise: float = 0.002
    drift: float = 0.005

    def irradiance(self, current: float, on_for: float, on_hours: float = 0.0) -> float:
        """Mean irradiance in mW/cm² at drive ``current`` A, ``on_for`` s after switch-on."""
        if current <= 0 or on_for < 0:
            return 0.0
        droop = self.warmup_droop * (1.0 - math.exp(-on_for / self.warmup_time))
        aging = self.aging_per_hour * on_hours
        return self.irradiance_per_amp * current * (1.0 - droop) * (1.0 - aging)
