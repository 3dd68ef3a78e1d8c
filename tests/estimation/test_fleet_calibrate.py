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


def test_trip_estimate_contract(telem_sim):
    model = load_model(None)
    out = trip_estimate(model, telem_sim.logs[0])
    assert {"mass_kg", "uncertainty_kg", "time_weighted_kg", "segments", "removed"} <= set(out)
    assert len(out["segments"]) >= 3
    starts = [s["start_s"] for s in out["segments"]]
    assert starts == sorted(starts)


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
