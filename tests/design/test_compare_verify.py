"""Designs judged under the true distribution, and the nonlinear check of the linear model."""

from __future__ import annotations

import numpy as np
import pytest

from busuq.design.compare import compare, violated_probability
from busuq.design.constraints import Limits
from busuq.design.problem import make_problem
from busuq.design.spectral import RoadSpectrum
from busuq.design.verify import verify
from busuq.uq import load_distribution


def test_violated_probability_equals_the_closed_form_mass_thresholds() -> None:
    """Table 1's closed chamber sags below 0.21 m above the mass m* where
    (p_0 / p_m0)^(1/lambda) h_0 = 0.21 m, and its gauge pressure F_0 / A passes 1.0 MPa above
    m_p; the violated probabilities are 1 - F(m*) and 1 - F(m_p)."""
    p = make_problem(limits=Limits(static_height_min_m=0.21, gauge_pressure_max_pa=1.0e6))
    vp = violated_probability(p, p.baseline)
    share = 9.81 * 4.425 / (2 * 8.85)  # corner load per kg
    pm0 = 7.75e5 * (0.3 / 0.21) ** 1.3
    m_star = (pm0 - 101_000.0) * 0.042 / share
    m_p = 1.0e6 * 0.042 / share
    d = p.distribution
    assert vp["static_height_min_m"] == pytest.approx(1 - float(d.cdf(m_star)), rel=1e-6)
    assert vp["gauge_pressure_max_pa"] == pytest.approx(1 - float(d.cdf(m_p)), rel=1e-6)
    assert vp["static_height_max_m"] == 0.0 and vp["dlc_worst"] == 0.0


def test_violated_probability_counts_the_empty_bus_atom() -> None:
    """20 % of the fleet empty at 12,200 kg: Table 1 stands taller than a 0.28 m ride-height
    maximum below the mass m* where (p_0 / p_m0)^(1/lambda) h_0 = 0.28 m, so the violated
    probability is the atom plus the continuous part below m*."""
    from busuq.uq import Mixture, Normal, PointMass, Truncated

    cont = Truncated(Normal(16_000.0, 2_000.0), 12_200.0, 20_000.0)
    dist = Mixture([PointMass(12_200.0), cont], [0.2, 0.8])
    p = make_problem(dist=dist, limits=Limits(static_height_max_m=0.28))
    vp = violated_probability(p, p.baseline)
    share = 9.81 * 4.425 / (2 * 8.85)
    m_star = (7.75e5 * (0.3 / 0.28) ** 1.3 - 101_000.0) * 0.042 / share
    assert 12_200.0 < m_star < 20_000.0
    expect = 0.2 + 0.8 * float(cont.cdf(m_star))
    assert vp["static_height_max_m"] == pytest.approx(expect, rel=1e-6)
    assert vp["static_height_max_m"] > 0.2


@pytest.mark.slow
def test_the_ass1_optimal_closed_chamber_fails_the_real_fleet() -> None:
    """The paper's thesis in design: optimal under Ass1, the closed chamber sags below the
    window and exceeds the pressure limit for the heaviest real buses; optimal under Real
    it meets them on Real's band."""
    p = make_problem(mass_nodes=10)
    res = compare(p, {"real": load_distribution("real"), "ass1": load_distribution("ass1")},
                  starts=4)
    d = res.to_dict()["optima"]
    real_judged = d["ass1"]["under_real"]
    assert real_judged["statistics"]["static_height_min_m"] < 0.20
    assert real_judged["statistics"]["gauge_pressure_max_pa"] > 1.2e6
    assert real_judged["violated_probability"]["static_height_min_m"] > 0.01
    assert d["ass1"]["under_own"]["constraints"]["static_height_min_m"]["margin"] >= 0
    assert all(c["margin"] >= 0 for c in d["real"]["under_real"]["constraints"].values())
    assert d["real"]["under_own"]["statistics"] == d["real"]["under_real"]["statistics"]


@pytest.mark.slow
def test_verify_agrees_with_the_linear_prediction_on_a_class_a_road(independent_model) -> None:
    """Small amplitudes (class A): the nonlinear MuJoCo model's W_k RMS, deflection and
    wheel load are the linear model's at the same masses within a few per cent."""
    p = make_problem(road=RoadSpectrum(iso_class="A"))
    out = verify(p, {"baseline": p.baseline}, 4, seed=2).to_dict()
    v = out["baseline"]
    masses = np.array(out["masses_kg"])
    assert np.all((masses >= 12_200) & (masses <= 20_000))
    lin = np.array(v["per_mass"]["wk_rms_linear_mps2"])
    np.testing.assert_allclose(lin, independent_model[0](p.baseline, masses, p.road), rtol=2e-3)
    nl = np.array(v["per_mass"]["wk_rms_nonlinear_mps2"])
    assert np.all(np.abs(nl / lin - 1) < 0.05)
    rel = v["relative_difference"]
    assert abs(rel["wk_rms_mean_mps2"]) < 0.02
    assert abs(rel["dlc_worst"]) < 0.05 and abs(rel["travel_ratio_max"]) < 0.05
    # the static heights both sides report are the closed form (p0 / p_m0)^(1/lambda) h0
    share = 9.81 * 4.425 / (2 * 8.85)
    h = (7.75e5 / (masses * share / 0.042 + 101_000.0)) ** (1 / 1.3) * 0.3
    assert v["linear"]["static_height_min_m"] == pytest.approx(h.min(), rel=1e-12)
    assert v["nonlinear"]["static_height_min_m"] == pytest.approx(h.min(), rel=1e-12)



@pytest.mark.slow
def test_verify_numbers_do_not_depend_on_batching_or_dask() -> None:
    p = make_problem(road=RoadSpectrum(iso_class="A", band_hz=(0.5, 40.0)))
    kw = {"seed": 4, "window_s": 20.0, "settle_s": 2.0}
    a = verify(p, {"b": p.baseline}, 3, batch=3, **kw)
    b = verify(p, {"b": p.baseline}, 3, batch=1, **kw)
    c = verify(p, {"b": p.baseline}, 3, batch=2, workers=2, **kw)
    for other in (b, c):
        assert other.designs["b"].nonlinear == a.designs["b"].nonlinear
        np.testing.assert_array_equal(other.masses_kg, a.masses_kg)
    assert a.nfev == 3 and a.success


def test_verify_arguments_are_checked() -> None:
    p = make_problem()
    with pytest.raises(ValueError, match="window_s"):
        verify(p, {"b": p.baseline}, 2, window_s=30.0)
    with pytest.raises(ValueError, match="n=0"):
        verify(p, {"b": p.baseline}, 0)
    with pytest.raises(ValueError, match="scheduler"):
        verify(p, {"b": p.baseline}, 2, scheduler="localhost:8786")
