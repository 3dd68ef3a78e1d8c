import numpy as np
import pytest

from busuq.estimation.bus import eq14_residual_n
from busuq.estimation.simulate import simulate_batch


def _residual(tr):
    v = tr["variation"]
    c = tr["conditions"]
    return eq14_residual_n(
        mass_kg=tr["mass_kg"],
        accel_mps2=tr["accel_mps2"],
        speed_mps=tr["speed_mps"],
        torque_nm=tr["torque_nm"],
        grade_rad=tr["grade_rad"],
        brake_force_n=tr["brake_force_n"],
        wind_mps=c.wind_mps,
        efficiency=v.efficiency,
        drag_scale=v.drag_scale,
        rotational_scale=v.rotational_scale,
        rolling_scale=c.rolling_scale,
    )


def test_residual_of_eq14_is_fe_at_50hz():
    res = simulate_batch([14_000.0], 0, duration_s=120.0, rate_hz=50.0)
    tr = res.truth[0]
    np.testing.assert_allclose(_residual(tr), tr["fe_n"], atol=1e-6)
    assert np.std(tr["fe_n"]) > 10.0  # F_e is really there


def test_residual_is_fe_for_varying_bus_and_telematics(telem_sim):
    for tr in telem_sim.truth:
        np.testing.assert_allclose(_residual(tr), tr["fe_n"], atol=1e-6)


def test_same_seed_same_log_other_seed_other_log():
    a = simulate_batch([15_000.0, 16_000.0], 42, duration_s=60.0)
    b = simulate_batch([15_000.0, 16_000.0], 42, duration_s=60.0)
    c = simulate_batch([15_000.0, 16_000.0], 43, duration_s=60.0)
    for x, y in zip(a.logs, b.logs, strict=True):
        np.testing.assert_array_equal(x.speed_mps, y.speed_mps)
        np.testing.assert_array_equal(x.motor_torque_nm, y.motor_torque_nm)
    assert not np.array_equal(a.logs[0].accel_mps2, c.logs[0].accel_mps2)


def test_sensor_conventions(road_sim):
    for log, tr in zip(road_sim.logs, road_sim.truth, strict=True):
        assert np.all(np.diff(log.time_s) == pytest.approx(0.1))
        assert np.all(log.speed_mps[tr["speed_mps"] < 1 / 3.6] == 0.0)
        np.testing.assert_array_equal(log.motor_torque_nm, np.round(log.motor_torque_nm))
        assert set(np.unique(log.brake)) <= {0, 1}
        standing = (tr["speed_mps"] == 0.0) & (tr["accel_mps2"] == 0.0)
        assert standing.sum() > 100 and np.all(log.brake[standing] == 1)  # brake held
        assert log.motor_torque_nm.max() <= 2800 and log.motor_torque_nm.min() >= -1500
        assert log.speed_mps.max() <= 70 / 3.6 + 0.1
        # accelerometer = dv/dt + g sin(alpha) + noise (bias 0 here)
        err = log.accel_mps2 - tr["accel_mps2"] - 9.81 * np.sin(tr["grade_rad"])
        assert abs(err.mean()) < 0.01 and 0.02 < err.std() < 0.06
        assert (log.motor_torque_nm < 0).mean() > 0.1  # regeneration happens
        assert tr["speed_mps"].max() > 5.0


def test_telematics_gaps_and_passengers(telem_sim):
    for log in telem_sim.logs:
        dt = np.diff(log.time_s)
        gaps = dt[dt > 1.5]
        assert gaps.size >= 1
        assert np.all((gaps >= 5) & (gaps <= 122))
        missing = 1 - len(log) / (log.time_s[-1] + 1)
        assert 0.015 < missing < 0.12
        m = log.mass_timeline_kg
        changes = np.flatnonzero(np.diff(m) != 0) + 1
        assert changes.size >= 3  # passengers boarded or alighted at several stops
        # mass changes only while standing (speed 0 at the change, or across a gap)
        for i in changes:
            assert log.speed_mps[i] == 0.0 or log.time_s[i] - log.time_s[i - 1] > 1.5
        assert m.min() >= 12_000 and m.max() <= 20_000


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="masses_kg"):
        simulate_batch([100.0], 0, duration_s=60.0)
    with pytest.raises(ValueError, match="rate_hz=3"):
        simulate_batch([15_000.0], 0, duration_s=60.0, rate_hz=3.0)
    with pytest.raises(ValueError, match="mode="):
        simulate_batch([15_000.0], 0, duration_s=60.0, mode="track")
