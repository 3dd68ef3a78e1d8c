import numpy as np
import pytest

from busuq.estimation.calibrate import calibrate
from busuq.estimation.fleet import segment_masses, trip_estimate
from busuq.estimation.logs import preprocess
from busuq.estimation.model_io import load_model
from busuq.estimation.simulate import simulate_batch


def test_segment_masses_follow_passenger_changes():
    res = simulate_batch(
        [14_000.0],
        5,
        duration_s=1500.0,
        rate_hz=10.0,
        mode="telematics",
        fe_rms_n=0.0,
        sensor_noise=False,
        gap_fraction=0.0,
    )
    prep = preprocess(res.logs[0])
    seg = segment_masses(prep, prior_std_kg=5000.0)
    # true mass per segment (constant inside a segment)
    true = np.array(
        [prep.mass_timeline_kg[prep.segment_id == s].mean() for s in seg["segment_ids"]]
    )
    big = seg["valid_s"] > 40
    assert big.sum() >= 5 and np.ptp(true[big]) > 300
    err = seg["mass_kg"][big] / true[big] - 1
    assert np.max(np.abs(err)) < 0.03
    assert np.corrcoef(seg["mass_kg"][big], true[big])[0, 1] > 0.9
    # no prior (the default): every segment from its own rows, nothing pulls it towards the
    # trip mass: as close to the truth, and spread at least as wide as with any prior
    free = segment_masses(prep)
    err_free = free["mass_kg"][big] / true[big] - 1
    assert np.max(np.abs(err_free)) < 0.03
    # a weak prior (5,000 kg) hardly moves a segment; a strong one shrinks the spread
    assert np.max(np.abs(free["mass_kg"][big] - seg["mass_kg"][big]) / true[big]) < 1e-3
    strong = segment_masses(prep, prior_std_kg=300.0)
    spreads = [np.std(d["mass_kg"][big]) for d in (free, seg, strong)]
    assert spreads[0] >= spreads[1] > spreads[2]
    assert spreads[2] < 0.9 * spreads[0]
    assert np.all(free["se_kg"] > 0) and np.all(free["driving_s"] >= free["valid_s"])
    # exact sensors, no unmodelled force: the errors are a small fraction of the mass
    assert np.all(free["se_kg"][big] < 0.01 * true[big])


def test_trip_estimate_contract(telem_sim):
    model = load_model(None)
    out = trip_estimate(model, telem_sim.logs[0])
    assert {"mass_kg", "uncertainty_kg", "time_weighted_kg", "time_weighted_se_kg", "segments",
            "removed", "driving_s", "unreported_driving_s", "trip_noise_rel"} <= set(out)
    assert len(out["segments"]) >= 3
    starts = [s["start_s"] for s in out["segments"]]
    assert starts == sorted(starts)
    seg = out["segments"]
    assert all(s["se_kg"] > 0 and s["driving_s"] >= s["valid_s"] > 0 for s in seg)
    d = np.array([s["driving_s"] for s in seg])
    m = np.array([s["mass_kg"] for s in seg])
    assert out["time_weighted_kg"] == pytest.approx(float(d @ m / d.sum()))
    # every driving second is in a reported segment or counted as unreported
    assert d.sum() + out["unreported_driving_s"] == pytest.approx(out["driving_s"])


@pytest.fixture(scope="module")
def service_trips(built_once):
    from busuq.estimation.service import simulate_service

    return built_once("service_trips",
                      lambda: simulate_service("unimodal", 12, 31, duration_s=1500.0))


def test_segment_errors_are_calibrated_and_the_ridge_prior_shrinks(service_trips):
    """Unshrunk segment estimates scatter about the truth as their se say; the ridge
    prior pulls them towards the trip's mass."""
    model = load_model(None)
    z, dev_free, dev_ridge = [], [], []
    for lg in service_trips.logs:
        prep = preprocess(lg)
        free = trip_estimate(model, prep)
        ridge = trip_estimate(model, prep, prior_std_kg=1500.0)
        for s, r in zip(free["segments"], ridge["segments"], strict=True):
            sel = (prep.time_s >= s["start_s"]) & (prep.time_s < s["end_s"])
            t = float(prep.mass_timeline_kg[sel].mean())
            assert np.ptp(prep.mass_timeline_kg[sel]) == 0.0  # the mass changes only at stops
            z.append((s["mass_kg"] - t) / s["se_kg"])
            dev_free.append(abs(s["mass_kg"] - free["mass_kg"]))
            dev_ridge.append(abs(r["mass_kg"] - ridge["mass_kg"]))
    z = np.array(z)
    assert z.size > 150
    assert 0.8 < z.std() < 1.3 and abs(z.mean()) < 0.3
    assert np.mean(dev_ridge) < np.mean(dev_free)


def test_service_scenarios_have_the_documented_shape():
    from busuq.estimation.service import passenger_schedules

    init, stops = passenger_schedules("terminal", 40, 1)
    m = np.concatenate(stops)
    assert m.min() == 12_200.0 and m.max() <= 20_000.0
    assert np.all(np.isclose((m - 12_200.0) % 68.0, 0.0) | np.isclose((m - 12_200.0) % 68.0,
                                                                       68.0))
    assert np.mean(m == 12_200.0) > 0.04  # the empty legs to the terminal
    _, stops = passenger_schedules("rush_hour", 200, 2)
    level = np.array([np.mean(s[20:]) for s in stops])
    # two humps: rush hour (35 % of the trips, ~18,000 kg) and off-peak (~13,800 kg)
    assert np.mean(level > 16_500.0) > 0.25 and np.mean(level < 14_500.0) > 0.45
    assert np.mean((level > 14_500.0) & (level < 16_500.0)) < 0.15
    with pytest.raises(ValueError, match="scenario='x' is not one of"):
        passenger_schedules("x", 1, 0)
    with pytest.raises(ValueError, match="stop_masses_kg needs mode='telematics'"):
        simulate_batch([14_000.0], 0, duration_s=60.0, stop_masses_kg=[[15_000.0]])
    with pytest.raises(ValueError, match=r"stop_masses_kg\[0\] must be a non-empty list"):
        simulate_batch([14_000.0], 0, duration_s=60.0, rate_hz=1.0, mode="telematics",
                       stop_masses_kg=[[50_000.0]])


def test_scheduled_stop_masses_are_what_the_bus_carries(service_trips):
    lg = service_trips.logs[0]
    t = lg.mass_timeline_kg
    changes = t[np.flatnonzero(np.diff(t)) + 1]
    # each change of mass is the next scheduled stop's (or the same mass repeated)
    _, stops = __import__("busuq.estimation.service", fromlist=["x"]).passenger_schedules(
        "unimodal", 12, np.random.default_rng(31))
    assert set(np.round(changes)) <= set(np.round(stops[0]))
    truth = service_trips.driving_time_truth()
    assert truth.size == sum(m.size for m in service_trips.moving_masses_kg)
    assert truth.min() >= 12_200.0


def test_calibrate_requires_labels_and_enough_logs(telem_sim, road_sim):
    model = load_model(None)
    with pytest.raises(ValueError, match="at least 3"):
        calibrate(model, road_sim.logs[:2])
    logs = list(road_sim.logs)
    logs[0] = type(logs[0])(**{**logs[0].__dict__, "mass_kg": None})
    with pytest.raises(ValueError, match="mass_kg missing"):
        calibrate(model, logs)


def test_calibrate_learns_a_torque_gain(road_sim):
    """Logs whose labels are 2 % above the truth look like a bus with torque gain 1/1.02."""
    model = load_model(None)
    logs = [type(lg)(**{**lg.__dict__, "mass_kg": lg.mass_kg * 1.02}) for lg in road_sim.logs]
    cal = calibrate(model, logs, crops_per_log=1, fine_tune_epochs=2)
    for lg in logs:
        base = model.predict(lg, "dnn").mass_kg
        assert cal.predict(lg, "dnn").mass_kg / base == pytest.approx(1.02, abs=0.006)
    assert cal.rls.scale_ == pytest.approx(1.02, abs=0.01)
    assert cal.report["n_logs"] == 4 and "in_sample" in cal.report
