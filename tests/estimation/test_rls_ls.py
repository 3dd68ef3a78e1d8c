import numpy as np
import pytest

from busuq.estimation.logs import preprocess
from busuq.estimation.physics import FEATURE_NAMES, LSEstimator, fit_ls, log_features
from busuq.estimation.rls import RLSEstimator, rls_trajectory


def test_rls_exact_regression_converges():
    rng = np.random.default_rng(0)
    phi = rng.normal(0, 0.7, 3000)
    m = 16_543.0
    traj = rls_trajectory(phi, m * phi, forgetting=0.9995)
    assert traj[-1] == pytest.approx(m, rel=1e-9)


def test_rls_recovers_mass_on_exact_simulated_logs(exact_sim):
    for log in exact_sim.logs:
        est = RLSEstimator().predict(log)
        assert est.mass_kg == pytest.approx(log.mass_kg, rel=1e-3)
        assert est.method == "rls" and est.valid_s > 300


def test_ls_recovers_mass_on_exact_simulated_logs(exact_sim):
    for log in exact_sim.logs:
        assert LSEstimator().predict(log).mass_kg == pytest.approx(log.mass_kg, rel=1e-3)


def test_ls_removes_efficiency_and_bias():
    """Synthetic rows built from the traction/regeneration model of physics.py."""
    rng = np.random.default_rng(1)
    n = 4000
    phi = rng.normal(0, 0.8, n)
    tr = (phi > 0).astype(float)
    m, c = 15_000.0, 600.0
    a_tr, a_rg = 0.9 / 0.86, 0.86 / 0.9
    y = np.where(tr > 0, a_tr, a_rg) * (m * phi + c)
    x = np.column_stack([phi * tr, tr, phi * (1 - tr), 1 - tr])
    fit = fit_ls(x, y)
    assert fit.both_signs
    assert fit.mass_kg == pytest.approx(m, rel=1e-9)


def test_scale_calibration_is_least_squares(road_sim):
    preps = [preprocess(lg) for lg in road_sim.logs]
    labels = np.array([p.label_kg for p in preps]) * 1.02
    est = RLSEstimator().fit(preps, labels)
    raw = np.array([RLSEstimator().predict(p).mass_kg for p in preps])
    assert est.scale_ == pytest.approx(labels @ raw / (raw @ raw))
    with pytest.raises(ValueError, match="forgetting"):
        rls_trajectory(np.ones(3), np.ones(3), forgetting=1.5)


def test_features_shape_and_finite(road_sim, telem_sim):
    for lg in road_sim.logs + telem_sim.logs:
        f = log_features(preprocess(lg))
        assert f.shape == (len(FEATURE_NAMES),) and np.all(np.isfinite(f))


def test_ls_falls_back_without_regeneration():
    """Only traction rows: a 2-parameter fit (slope + offset) still recovers the mass."""
    rng = np.random.default_rng(2)
    phi = rng.uniform(0.05, 1.2, 2000)
    m, c = 17_250.0, -300.0
    x = np.column_stack([phi, np.ones_like(phi), np.zeros_like(phi), np.zeros_like(phi)])
    fit = fit_ls(x, m * phi + c)
    assert not fit.both_signs
    assert fit.mass_kg == pytest.approx(m, rel=1e-9)
