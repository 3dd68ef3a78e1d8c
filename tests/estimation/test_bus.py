import numpy as np
import pytest

from busuq.estimation.bus import (
    NOMINAL,
    BusSpec,
    BusVariation,
    TripConditions,
    aero_force_n,
    rolling_coefficient,
    torque_for_force_nm,
    tractive_force_n,
)


def test_tractive_force_closed_form():
    k = 6.2 / 0.478
    np.testing.assert_allclose(tractive_force_n(1000.0), 1000.0 * k * 0.9)
    np.testing.assert_allclose(tractive_force_n(-1000.0), -1000.0 * k / 0.9)
    np.testing.assert_allclose(
        tractive_force_n([-500.0, 0.0, 500.0], efficiency=0.85),
        [-500 * k / 0.85, 0.0, 500 * k * 0.85],
    )


def test_torque_for_force_inverts():
    t = np.linspace(-1500, 2800, 41)
    np.testing.assert_allclose(torque_for_force_nm(tractive_force_n(t)), t, atol=1e-9)


def test_aero_and_rolling_closed_form():
    v = 70 / 3.6
    np.testing.assert_allclose(aero_force_n(v), 0.5 * 0.65 * 7.8 * 1.206 * v * v)
    np.testing.assert_allclose(aero_force_n(-v), -aero_force_n(v))
    np.testing.assert_allclose(rolling_coefficient(10.0), 0.0076 + 0.000056 * 36.0)
    assert NOMINAL.drag_area_m2 == pytest.approx(0.65 * 7.8)


def test_spec_validation_names_field_and_range():
    with pytest.raises(ValueError, match=r"wheel_radius_m=-1.0 m is outside the allowed range"):
        BusSpec(wheel_radius_m=-1.0)
    with pytest.raises(ValueError, match="unknown BusSpec keys"):
        BusSpec.from_dict({"colour": 1})
    assert BusSpec.from_dict(NOMINAL.to_dict()) == NOMINAL


def test_variation_sampling_is_in_range_and_seeded():
    a = [BusVariation.sample(np.random.default_rng(5)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(1)
    for _ in range(50):
        v, c = BusVariation.sample(rng), TripConditions.sample(rng)
        for obj in (v, c):
            for k, (lo, hi) in obj.RANGES.items():
                assert lo <= getattr(obj, k) <= hi
