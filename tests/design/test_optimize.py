"""The optimisers: known optima, determinism, a second optimiser, infeasibility."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize as sopt

from busuq.design.constraints import Limits
from busuq.design.evaluation import evaluate
from busuq.design.optimize import InfeasibleProblem, optimize
from busuq.design.pareto import pareto
from busuq.design.problem import make_problem

#: Everything of the default problem fixed but the free height (Table 1 values, no aux).
_FIX_ALL_BUT_HEIGHT = {"air_spring.free_pressure_pa": 7.75e5,
                       "air_spring.effective_area_m2": 0.042,
                       "damper.damping_n_s_per_m": 11_085.0,
                       "air_spring.auxiliary_volume_m3": 0.0}
_LOOSE = Limits(static_height_min_m=0.05, static_height_max_m=0.32, bump_stop_m=0.01,
                dlc_max=5.0, gauge_pressure_max_pa=1e8)


def test_recovers_the_closed_form_optimum_at_the_ride_height_limit() -> None:
    """Free height alone, every limit loose but the highest static height: the comfort
    falls as the chamber grows (softer spring), so the optimum puts the lightest band
    mass at the window's top, h_m0 = (p_0 / p_m0)^(1/lambda) h_0 = 0.32 (1 - tol) m with
    p_m0 = m g l_r / (2 (l_f + l_r) A) + p_atm (closed form)."""
    p = make_problem(fixed=_FIX_ALL_BUT_HEIGHT, limits=_LOOSE, mass_nodes=8)
    tol = 1e-4
    res = optimize(p, starts=3, tolerance=tol)
    m_lo = p.band_kg[0]
    pm0 = m_lo * 9.81 * 4.425 / (2 * 8.85 * 0.042) + 101_000.0
    h0_star = 0.32 * (1 - tol) / (7.75e5 / pm0) ** (1 / 1.3)
    assert res.design["air_spring.free_height_m"] == pytest.approx(h0_star, rel=1e-6)
    assert res.best.constraints["static_height_max_m"]["active"]
    assert res.best.feasible


def test_recovers_an_interior_optimum_found_by_a_bounded_scalar_search() -> None:
    """Damping alone under loose limits: the comfort has an interior minimum in c; SLSQP
    lands where scipy's bounded Brent search on the same evaluation does."""
    fixed = dict(_FIX_ALL_BUT_HEIGHT)
    fixed.pop("damper.damping_n_s_per_m")
    fixed["air_spring.free_height_m"] = 0.3
    p = make_problem(fixed=fixed, limits=_LOOSE, mass_nodes=8)
    res = optimize(p, starts=3)
    ref = sopt.minimize_scalar(
        lambda c: evaluate(p, {"damper.damping_n_s_per_m": c}).objective,
        bounds=(2000.0, 40000.0), method="bounded", options={"xatol": 1e-3})
    assert 2000.0 < ref.x < 40000.0
    assert res.best.objective == pytest.approx(ref.fun, rel=1e-6)
    assert res.design["damper.damping_n_s_per_m"] == pytest.approx(ref.x, rel=2e-2)


def _small_problem(**kw):
    return make_problem(fixed={"air_spring.free_pressure_pa": 7.75e5,
                               "air_spring.auxiliary_volume_m3": 0.0}, mass_nodes=8, **kw)


def test_same_seed_same_design() -> None:
    p = _small_problem()
    a = optimize(p, starts=3, seed=7)
    b = optimize(p, starts=3, seed=7)
    assert a.design == b.design
    assert a.evaluations == b.evaluations
    c = optimize(p, starts=3, seed=8)
    assert c.best.objective == pytest.approx(a.best.objective, rel=1e-3)


@pytest.mark.slow
def test_differential_evolution_confirms_the_slsqp_optimum() -> None:
    """A global method (scipy's differential evolution, polished) reaches the multi-start
    SLSQP optimum within 1 %, and SLSQP is not worse."""
    p = _small_problem()
    s = optimize(p, starts=6)
    d = optimize(p, method="de", seed=1, de_options={"popsize": 8, "maxiter": 25})
    assert d.best.feasible and s.best.feasible
    assert s.best.objective <= d.best.objective * (1 + 1e-4)
    assert d.best.objective == pytest.approx(s.best.objective, rel=1e-2)


def test_the_optimum_meets_every_limit_on_the_band_grid() -> None:
    p = _small_problem()
    res = optimize(p, starts=3)
    assert res.best.feasible
    assert all(c["margin"] >= 0 for c in res.best.constraints.values())
    assert res.best.objective < res.baseline.objective
    for key in ("objective", "wk_rms_mean_mps2", "wk_rms_std_mps2"):
        assert res.improvement()[key] == pytest.approx(
            res.best.statistics[key] / res.baseline.statistics[key] - 1)


def test_an_infeasible_problem_names_the_closest_design_and_its_violations() -> None:
    p = _small_problem(limits=Limits(dlc_max=0.01))
    with pytest.raises(InfeasibleProblem) as info:
        optimize(p, starts=2)
    exc = info.value
    assert not exc.closest.feasible
    names = [v[0] for v in exc.violated]
    assert "dlc_worst" in names
    assert exc.violated[0][3] == min(v[3] for v in exc.violated)  # worst first
    assert "dlc_worst" in str(exc) and "closest design" in str(exc)


def test_pareto_front_is_non_dominated_and_deterministic() -> None:
    fixed = dict(_FIX_ALL_BUT_HEIGHT)
    fixed.pop("damper.damping_n_s_per_m")
    fixed["air_spring.free_height_m"] = 0.3
    p = make_problem(fixed=fixed, mass_nodes=6)
    a = pareto(p, pop_size=16, generations=12, seed=3)
    b = pareto(p, pop_size=16, generations=12, seed=3)
    assert [e.design for e in a.front] == [e.design for e in b.front]
    pts = np.array([[e.statistics["objective"], e.statistics["dlc_worst"]] for e in a.front])
    assert len(pts) >= 2
    for i in range(len(pts)):
        dominated = np.all(pts <= pts[i], axis=1) & np.any(pts < pts[i], axis=1)
        assert not dominated.any()
    others = [k for k in a.front[0].constraints if k != "dlc_worst"]
    assert all(e.constraints[k]["margin"] >= 0 for e in a.front for k in others)
