import numpy as np
import pytest
import torch

from busuq.estimation.dnn import PAPER_LAYERS, PaperDNN, PhysicsDNN, paper_network
from busuq.estimation.logs import preprocess
from busuq.estimation.model_io import MassModel, load_model, save_model
from busuq.estimation.physics import FEATURE_NAMES, LSEstimator
from busuq.estimation.rls import RLSEstimator

torch.set_num_threads(1)
F = len(FEATURE_NAMES)


def _synthetic(n, seed):
    """Features whose first column sets a known log-mass bias: target = 0.03 * tanh(f1)."""
    rng = np.random.default_rng(seed)
    f = rng.normal(0, 1, (n, F))
    m_ls = np.full(n, 15_000.0)
    labels = m_ls * np.exp(0.03 * np.tanh(f[:, 1]))
    return f, m_ls, labels


def test_paper_network_structure():
    net = paper_network()
    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in lin] == [*PAPER_LAYERS, 1]
    assert lin[0].in_features == 4
    assert sum(isinstance(m, torch.nn.LeakyReLU) for m in net) == 10


def test_tiny_training_run_learns_and_is_deterministic():
    f, m_ls, y = _synthetic(400, 0)
    ft, mt, yt = _synthetic(200, 1)
    a = PhysicsDNN(n_members=2, epochs=60, seed=3).fit_features(f, m_ls, y)
    b = PhysicsDNN(n_members=2, epochs=60, seed=3).fit_features(f, m_ls, y)
    pa, sa = a.predict_features(ft, mt)
    pb, _ = b.predict_features(ft, mt)
    np.testing.assert_array_equal(pa, pb)  # same seed, same numbers
    assert pa.shape == (200,) and sa.shape == (200,) and np.all(sa > 0)
    err_before = np.sqrt(np.mean(np.log(mt / yt) ** 2))  # untrained net predicts ~0
    err_after = np.sqrt(np.mean(np.log(pa / yt) ** 2))
    assert err_after < 0.35 * err_before
    c = PhysicsDNN(n_members=2, epochs=60, seed=4).fit_features(f, m_ls, y)
    assert not np.array_equal(c.predict_features(ft, mt)[0], pa)


def test_calibration_learns_offset():
    f, m_ls, y = _synthetic(300, 2)
    d = PhysicsDNN(n_members=2, epochs=40, seed=0).fit_features(f, m_ls, y)
    before = d.predict_features(f, m_ls)[0]
    d.calibrate_features(f, m_ls, y * 1.025, epochs=0)
    assert d.offset_ == pytest.approx(np.log(1.025), abs=2e-3)
    np.testing.assert_allclose(
        d.predict_features(f, m_ls)[0], before * np.exp(d.offset_), rtol=1e-6
    )


def test_paper_dnn_tiny_fit_and_model_round_trip(tmp_path, road_sim):
    preps = [preprocess(lg) for lg in road_sim.logs]
    paper = PaperDNN(epochs=1, max_samples=3000, seed=0).fit(preps)
    est = paper.predict(preps[0])
    assert 5_000 < est.mass_kg < 30_000 and est.method == "paper-dnn"
    f, m_ls, y = _synthetic(100, 3)
    dnn = PhysicsDNN(n_members=2, epochs=5, seed=0).fit_features(f, m_ls, y)
    model = MassModel(dnn, paper, RLSEstimator(), LSEstimator(), "dnn", report={"kind": "test"})
    out = save_model(model, tmp_path / "m")
    assert {p.name for p in out.iterdir()} == {
        "config.json",
        "normaliser.json",
        "weights.pt",
        "report.json",
    }
    back = load_model(out)
    for m in ("dnn", "paper-dnn", "rls", "ls"):
        assert back.predict(preps[1], m).mass_kg == pytest.approx(
            model.predict(preps[1], m).mass_kg, rel=1e-6
        )
    assert back.report == {"kind": "test"}


def test_load_model_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing config.json"):
        load_model(tmp_path)


def test_shipped_pretrained_model_loads_and_predicts(road_sim):
    model = load_model(None)
    assert model.default_method in ("dnn", "rls", "ls")
    for lg in road_sim.logs:
        est = model.predict(lg)
        assert abs(est.mass_kg / lg.mass_kg - 1) < 0.05
        assert est.uncertainty_kg > 0
