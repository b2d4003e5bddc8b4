"""The dry run's coupon model reproduces the paper's ratios over a batch."""

from __future__ import annotations

import numpy as np
import pytest

from pmt_lab.reports.tables import table1, table2
from pmt_lab.simulators.coupons import CouponModel


def test_a_batch_of_specimens_reproduces_table_2() -> None:
    values = {}
    for seed in range(20):
        coupon = CouponModel(seed)
        values[f"S{seed}"] = {
            (step, region): coupon.read(step, "length", region) for (step, region) in coupon.sizes
        }
    t2 = table2(values)
    assert t2.swelling_ratio["irr"].mean == pytest.approx(1.70, abs=0.01)
    assert t2.shrinkage_ratio["irr"].mean == pytest.approx(0.963, abs=0.01)
    assert t2.shrinkage_ratio["non"].mean == pytest.approx(0.644, abs=0.01)
    assert t2.strain_differential.mean == pytest.approx(0.50, abs=0.02)
    t1 = table1(values)
    assert t1.rows[0].irr.mean == pytest.approx(20.3, abs=0.3)
    assert t1.rows[2].non.n == 0  # step 3: exposed coupon only


def test_readings_are_seeded_and_noisy() -> None:
    a, b = CouponModel(3), CouponModel(3)
    assert a.read(1, "length", "irr") == b.read(1, "length", "irr")
    readings = [a.read(1, "length", "irr") for _ in range(50)]
    assert 0 < float(np.std(readings)) < 0.05
    assert 0.25 < a.read(1, "thickness", "non") < 0.41


def test_true_shrinkage_is_step_6_over_step_2_near_the_paper() -> None:
    coupon = CouponModel(7)
    for region, paper in (("irr", 0.963), ("non", 0.644)):
        ratio = coupon.shrinkage(region)
        assert ratio == coupon.sizes[(6, region)] / coupon.sizes[(2, region)]
        assert abs(ratio - paper) < 0.05
