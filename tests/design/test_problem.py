"""The design problem as data and its evaluation, against direct computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from busuq.design.constraints import Limits
from busuq.design.evaluation import evaluate, measure_value
from busuq.design.problem import STATISTICS, expand_path, make_problem
from busuq.design.spectral import RoadSpectrum, responses
from busuq.envs.airspring import corner_loads, static_state
from busuq.envs.params import BusParams, with_overrides
from busuq.uq import Truncated, load_distribution


def test_the_defaults_are_the_reference_problem() -> None:
    p = make_problem()
    assert {v.path: (v.lower, v.upper) for v in p.variables} == {
        "air_spring.free_pressure_pa": (4e5, 1.5e6),
        "air_spring.effective_area_m2": (0.025, 0.07),
        "air_spring.free_height_m": (0.2, 0.5),
        "damper.damping_n_s_per_m": (2000.0, 40000.0),
        "air_spring.auxiliary_volume_m3": (0.0, 0.04),
    }
    for v in p.variables:
        assert v.targets == (f"front.{v.path}", f"rear.{v.path}")
    assert p.limits == Limits(0.20, 0.32, 0.12, 0.15, 1.2e6)
    assert p.road == RoadSpectrum("C", None, 13.89, (0.1, 40.0), "independent")
    assert p.road.gd == 256e-6
    assert (p.measure, p.k, p.band_quantiles) == ("mean+kstd", 1.0, (0.005, 0.995))
    assert p.mass_range_kg == (12_200.0, 20_000.0) == BusParams().mass_range_kg
    real = load_distribution("real")
    assert p.distribution.support == (12_200.0, 20_000.0)
    cut = float(real.cdf(12_200.0) + 1 - real.cdf(20_000.0))
    assert p.cut_probability == pytest.approx(cut, rel=1e-12)
    assert 0.03 < cut < 0.04  # "real puts 3.3 % of its probability below the empty bus"
    lo, hi = p.band_kg
    assert p.distribution.cdf(lo) == pytest.approx(0.005, abs=1e-9)
    assert p.distribution.cdf(hi) == pytest.approx(0.995, abs=1e-9)
    lev = make_problem(spring="levelled")
    assert [v.path for v in lev.variables] == [
        "air_spring.effective_area_m2", "air_spring.ride_height_m",
        "damper.damping_n_s_per_m", "air_spring.auxiliary_volume_m3"]
    assert lev.params_for(lev.lower).front.air_spring.levelling


def test_evaluation_equals_a_direct_computation() -> None:
    """Expectations by adaptive quadrature over the mass density of a Chebyshev
    interpolant of the comfort (40 masses), constraints on a fine grid from the static
    state and the wheel loads computed here."""
    p = make_problem()
    design = {"air_spring.free_pressure_pa": 9e5, "air_spring.effective_area_m2": 0.045,
              "air_spring.free_height_m": 0.28, "damper.damping_n_s_per_m": 6000.0,
              "air_spring.auxiliary_volume_m3": 0.006}
    e = evaluate(p, design)
    params = p.params_for(design)
    assert params.front.air_spring.auxiliary_volume_m3 == 0.006
    assert params.rear.damper.damping_n_s_per_m == 6000.0
    dist = Truncated(load_distribution("real"), 12_200.0, 20_000.0)
    x = np.cos(np.pi * (np.arange(40) + 0.5) / 40)
    y = responses(params, 16_100.0 + 3_900.0 * x).wk_rms_mps2
    cheb = np.polynomial.chebyshev.Chebyshev.fit(x, y, 39)

    def comfort(m):
        return cheb((m - 16_100.0) / 3_900.0)

    mean = integrate.quad(lambda m: comfort(m) * dist.pdf(m), 12_200, 20_000,
                          epsrel=1e-12)[0]
    var = integrate.quad(lambda m: (comfort(m) - mean) ** 2 * dist.pdf(m), 12_200, 20_000,
                         epsrel=1e-12)[0]
    s = e.statistics
    assert s["wk_rms_mean_mps2"] == pytest.approx(mean, rel=1e-6)
    assert s["wk_rms_std_mps2"] == pytest.approx(np.sqrt(var), rel=1e-4)
    assert s["objective"] == pytest.approx(mean + np.sqrt(var), rel=1e-6)
    lo, hi = (float(v) for v in dist.ppf([0.005, 0.995]))
    m = np.linspace(lo, hi, 801)
    st = static_state(params, m)
    r = responses(params, m)
    static_load = corner_loads(params, m) + 435.0 * 9.81
    assert s["static_height_min_m"] == pytest.approx(st.height_m.min(), rel=1e-12)
    assert s["static_height_max_m"] == pytest.approx(st.height_m.max(), rel=1e-12)
    gauge = st.load_n / params.front.air_spring.effective_area_m2
    assert s["gauge_pressure_max_pa"] == pytest.approx(gauge.max(), rel=1e-12)
    assert s["dlc_worst"] == pytest.approx((r.wheel_load_rms_n / static_load).max(), rel=1e-4)
    travel = 3 * r.deflection_rms_m / (st.height_m - 0.12)
    assert s["travel_ratio_max"] == pytest.approx(travel.max(), rel=1e-4)
    c = e.constraints
    assert c["dlc_worst"]["margin"] == pytest.approx(1 - s["dlc_worst"] / 0.15)
    assert c["static_height_min_m"]["margin"] == pytest.approx(s["static_height_min_m"] - 0.2)
    assert c["static_height_max_m"]["margin"] == pytest.approx(0.32 - s["static_height_max_m"])
    assert set(s) == set(STATISTICS)
    assert e.feasible == all(v["margin"] >= 0 for v in c.values())


def test_quantile_measure_is_the_comfort_quantile_over_the_fleet() -> None:
    p = make_problem(measure="quantile", quantile=0.9)
    e = evaluate(p, p.baseline_design())
    # direct: the comfort at many equal-probability masses (the comfort is smooth in m)
    u = (np.arange(2000) + 0.5) / 2000
    y = responses(p.baseline, p.distribution.ppf(u)).wk_rms_mps2
    assert e.objective == pytest.approx(np.quantile(y, 0.9), rel=2e-4)
    mean, std, obj = measure_value(p, e.nodes.wk_rms_mps2)
    assert obj == e.objective and mean == e.statistics["wk_rms_mean_mps2"]


def test_paths_vars_fixes_and_per_axle() -> None:
    params = BusParams()
    assert expand_path(params, "damper.damping_n_s_per_m") == (
        "front.damper.damping_n_s_per_m", "rear.damper.damping_n_s_per_m")
    assert expand_path(params, "front.tyre.stiffness_n_per_m") == (
        "front.tyre.stiffness_n_per_m",)
    p = make_problem(variables={"damper.damping_n_s_per_m": (5000.0, 9000.0),
                                "front.tyre.stiffness_n_per_m": (5e5, 8e5)},
                     fixed={"air_spring.auxiliary_volume_m3": 0.01})
    bounds = {v.path: (v.lower, v.upper) for v in p.variables}
    assert bounds["damper.damping_n_s_per_m"] == (5000.0, 9000.0)
    assert "front.tyre.stiffness_n_per_m" in bounds
    assert "air_spring.auxiliary_volume_m3" not in bounds
    x = p.params_for(p.lower)
    assert x.rear.air_spring.auxiliary_volume_m3 == 0.01
    assert x.front.tyre.stiffness_n_per_m == 5e5 and x.rear.tyre.stiffness_n_per_m == 650_000.0
    pa = make_problem(per_axle=True)
    assert len(pa.variables) == 10
    assert {v.targets for v in pa.variables} >= {("front.damper.damping_n_s_per_m",),
                                                 ("rear.damper.damping_n_s_per_m",)}


@pytest.mark.parametrize("kwargs, match", [
    ({"variables": {"damper.damping_n_s_per_m": (9000.0, 5000.0)}}, "inverted"),
    ({"variables": {"damper.damping_constant": (1.0, 2.0)}}, "unknown parameter path"),
    ({"variables": {"air_spring": (1.0, 2.0)}}, "group"),
    ({"variables": {"sim.integrator": (1.0, 2.0)}}, "not numeric"),
    ({"variables": {"air_spring.effective_area_m2": (-0.01, 0.05)}}, "valid range"),
    ({"variables": {"air_spring.polytropic_index": (0.5, 1.4)}}, "valid range"),
    ({"fixed": {"damper.damping_n_s_per_m": -5.0}}, "damping_n_s_per_m"),
    ({"per_axle": True, "fixed": {"front.damper.damping_n_s_per_m": 9000.0,
                                  "damper.damping_n_s_per_m": 9000.0}}, "both set|part|twice"),
    ({"mass_range_kg": (20_000.0, 12_200.0)}, "mass_range_kg"),
    ({"measure": "median"}, "measure"),
    ({"band_quantiles": (0.6, 0.9)}, "band_quantiles"),
])
def test_bad_problems_are_clear_errors(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        make_problem(**kwargs)


def test_fixing_half_of_a_shared_variable_is_refused() -> None:
    with pytest.raises(ValueError, match="part of the design variable"):
        make_problem(fixed={"front.damper.damping_n_s_per_m": 9000.0})


def test_a_user_bound_replaces_a_default_that_the_baseline_refuses() -> None:
    """Behind an orifice the auxiliary volume cannot be 0: the default bound [0, 0.04] m^3 is
    refused by name, a --var that replaces it is accepted (and evaluates)."""
    from busuq.envs.params import load_preset

    base = with_overrides(load_preset("levelled"), {
        f"{ax}.air_spring.{k}": v for ax in ("front", "rear")
        for k, v in (("auxiliary_volume_m3", 0.02), ("orifice_conductance_m3_per_s_pa", 1e-7))})
    with pytest.raises(ValueError, match=r"auxiliary_volume_m3: bound 0 is outside"):
        make_problem(base, spring="levelled")
    p = make_problem(base, spring="levelled",
                     variables={"air_spring.auxiliary_volume_m3": (0.005, 0.04)})
    var = {v.path: (v.lower, v.upper) for v in p.variables}
    assert var["air_spring.auxiliary_volume_m3"] == (0.005, 0.04)
    assert evaluate(p, p.baseline_design()).objective > 0
