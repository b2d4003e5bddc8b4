"""Twin test of the coupon calibration: simulated coupons with hidden parameters, fitted."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from pmt_lab.design.coupons import coupon_plate
from pmt_lab.errors import BadInputError
from pmt_lab.morph.calibrate import CouponShape, fit_material
from pmt_lab.morph.material import MaterialModel
from pmt_lab.printers import get_profile
from pmt_lab.simulators.film import bench_material, dried_coupons, scan_coupon

#: The coupons of the twin test: the widest strip (curl: rest curvature) and the disk
#: (e-cone: membrane tension against the rods), the cheapest pair that fixes both.
TWIN = ("strip-3", "disk")


def _turned(points: Any, seed: int) -> Any:
    """The scan in another frame: turned about the view axis and moved (a real scan)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.0, 2 * np.pi)
    rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return points @ rot.T + rng.normal(0.0, 5.0, 3)


@pytest.fixture(scope="module")
def twin() -> dict[str, Any]:
    profile = get_profile("photon-mono-2")
    plate = coupon_plate(profile)
    truth = bench_material(3)
    dried = dried_coupons(plate.design, profile, truth, TWIN)
    scans = {
        name: _turned(scan_coupon(v, f, seed=k), k)
        for k, (name, (v, f)) in enumerate(sorted(dried.items()))
    }

    def coupons() -> list[CouponShape]:
        out = []
        for name in TWIN:
            image, outline = plate.coupon(name).crop(plate.design, profile)
            out.append(CouponShape.from_bitmap(name, image, profile.pixel_pitch_x, outline))
        return out

    return {"truth": truth, "scans": scans, "coupons": coupons, "plate": plate}


@pytest.mark.timeout(900)
def test_fit_recovers_the_hidden_parameters(twin: dict[str, Any]) -> None:
    truth = twin["truth"]
    # the bench's film is not the model's default
    assert truth.membrane_relaxation != MaterialModel().membrane_relaxation
    assert truth.rod_rest_curvature != MaterialModel().rod_rest_curvature
    fit = fit_material(twin["coupons"](), twin["scans"])
    for name, p in fit.parameters.items():
        true = getattr(truth, name)
        # within three reported standard deviations (this seed: relaxation 0.8 sd,
        # curvature 2.6 sd off); the coverage over seeds is benchmarks/run.py calibration
        assert abs(p["value"] - true) <= 3.0 * p["sd"], (name, p, true)
        assert 0 < p["sd"] < 0.1 * abs(true), (name, p)
    assert fit.parameters["rod_rest_curvature"]["unit"] == "1/mm"
    for r in fit.residuals:
        # scanner noise 0.05 mm: a mean |d| of ~0.04 mm is noise alone
        assert r.mean_deviation_mm < 0.06, r
        assert r.mean_deviation_mm < r.paper_mean_deviation_mm
    assert 0.03 < fit.sigma_mm < 0.06


@pytest.mark.timeout(900)
def test_missing_and_foreign_scans_are_refused(twin: dict[str, Any]) -> None:
    scans = dict(twin["scans"])
    with pytest.raises(BadInputError, match="coupon disk: no scan"):
        fit_material(twin["coupons"](), {"strip-3": scans["strip-3"]})
    # the disk's scan given as the strip's: no pose and no parameters make it fit
    swapped = {"strip-3": scans["disk"], "disk": scans["disk"]}
    with pytest.raises(BadInputError, match="coupon strip-3: its scan does not match"):
        fit_material(twin["coupons"](), swapped)
