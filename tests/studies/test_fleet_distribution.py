"""The fleet distribution pipeline on a simulated bus with a known time-weighted truth."""

from __future__ import annotations

import numpy as np
import pytest

from busuq.estimation.fleet import trip_estimate
from busuq.estimation.logs import preprocess
from busuq.estimation.model_io import load_model
from busuq.estimation.service import simulate_service
from busuq.studies.fleet_distribution import (
    fit_fleet_distribution,
    measurements,
    quantile_summary,
    weighted_quantile_summary,
)

EMPTY, LADEN = 12_200.0, 20_000.0


def _terminal_fleet():
    # 32 trips: the folds and the effective sample size are over trips (their segments share
    # the trip estimate's error), and with half as many the atom's family and its twin
    # without the atom are within the folds' noise of each other
    fleet = simulate_service("terminal", 32, 41, duration_s=1800.0)
    model = load_model(None)
    trips = [trip_estimate(model, preprocess(lg)) for lg in fleet.logs]
    return fleet, trips


@pytest.fixture(scope="module")
def terminal_fleet(built_once):
    return built_once("terminal_fleet", _terminal_fleet)


def test_time_weighted_fit_matches_the_truth_and_finds_the_empty_bus(terminal_fleet):
    fleet, trips = terminal_fleet
    truth = fleet.driving_time_truth()
    share_empty = float(np.mean(truth == EMPTY))
    assert share_empty > 0.03  # the scenario drives empty to the terminal
    fd = fit_fleet_distribution(trips, (EMPTY, LADEN), seed=0)
    d = fd.main
    t = weighted_quantile_summary(truth)
    e = quantile_summary(d)
    assert e["mean_kg"] == pytest.approx(t["mean_kg"], rel=0.005)
    assert e["std_kg"] == pytest.approx(t["std_kg"], rel=0.06)
    assert e["q95_kg"] == pytest.approx(t["q95_kg"], rel=0.02)
    assert float(d.cdf(np.nextafter(EMPTY, 0.0))) == 0.0 and d.support[1] <= LADEN
    # the family with the point mass at the empty bus wins; the segment errors (about
    # 150 kg) cannot tell the atom from masses just above it, so the share within 200 kg of
    # the empty bus is what the data determine: it matches the truth's
    assert fd.main_kind.endswith("+atom") and fd.selected_by.startswith("cross-validated")
    assert sum(p for _, p in d.atoms) > 0.02
    near = float(np.mean(truth <= EMPTY + 200.0))
    assert float(d.cdf(EMPTY + 200.0)) == pytest.approx(near, abs=0.02)
    assert e["q01_kg"] == EMPTY
    cv = {k: v["cv_log_likelihood"] for k, v in fd.result.table().items()}
    assert cv[fd.main_kind] == max(cv.values())


def test_samples_and_main_options(terminal_fleet):
    _, trips = terminal_fleet
    x, se, w, g = measurements(trips, "time")
    xs, _, ws, _ = measurements(trips, "segment")
    xt, set_, wt, gt = measurements(trips, "trip")
    np.testing.assert_array_equal(x, xs)
    assert np.all(ws == 1.0) and not np.all(w == 1.0)
    assert w.sum() == pytest.approx(sum(s["driving_s"] for t in trips for s in t["segments"]))
    assert xt.size == len(trips) and np.all(gt == np.arange(len(trips)))
    np.testing.assert_allclose(xt, [t["time_weighted_kg"] for t in trips])
    assert np.all(set_ < np.array([t["uncertainty_kg"] for t in trips]))
    fixed = fit_fleet_distribution(trips, (EMPTY, LADEN), main="truncated_skewnorm")
    assert fixed.main_kind == "truncated_skewnorm" and fixed.selected_by == "user (--main)"
    with pytest.raises(ValueError, match="main='gamma' is not one of the fitted kinds"):
        fit_fleet_distribution(trips, (EMPTY, LADEN), main="gamma")
    with pytest.raises(ValueError, match="samples='day' is not one of"):
        measurements(trips, "day")
    with pytest.raises(ValueError, match="only 32 trip mass estimates, at least 40"):
        fit_fleet_distribution(trips, (EMPTY, LADEN), samples="trip", min_measurements=40)


def test_weighted_quantile_summary_is_the_weighted_distribution():
    v = np.array([1.0, 2.0, 3.0, 4.0])
    w = np.array([1.0, 1.0, 1.0, 97.0])
    s = weighted_quantile_summary(v, w)
    assert s["mean_kg"] == pytest.approx((1 + 2 + 3 + 4 * 97) / 100)
    assert s["q01_kg"] == 1.0 and s["q05_kg"] == 4.0 and s["q50_kg"] == 4.0
    r = np.random.default_rng(0).normal(size=10_001)
    np.testing.assert_allclose(weighted_quantile_summary(r)["q50_kg"], np.median(r))
