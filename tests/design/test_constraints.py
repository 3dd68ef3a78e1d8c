"""The constraint table: every use of a constraint follows from its row (one place)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from busuq.design.compare import compare, violated_probability
from busuq.design.constraints import CONSTRAINTS, Constraint, Limits
from busuq.design.evaluation import evaluate, evaluate_params
from busuq.design.optimize import ScaledEvaluator, optimize
from busuq.design.pareto import FrontProblem
from busuq.design.problem import STATISTICS, make_problem
from busuq.design.report import compare_report, run_report
from busuq.design.spectral import RoadSpectrum, responses
from busuq.design.verify import verify
from busuq.uq import load_distribution
from busuq.utils.atomic import write_files

#: A small problem: damping and area free, the 1-40 Hz band (a 10 s check window suffices).
FIXED = {"air_spring.free_pressure_pa": 7.75e5, "air_spring.auxiliary_volume_m3": 0.0,
         "air_spring.free_height_m": 0.3}
ROAD = RoadSpectrum(band_hz=(1.0, 40.0))
#: The sixth constraint: RMS suspension deflection of every corner <= 8.8 mm (Table 1 has
#: 8.3 mm, the optimum without it 9.2 mm).
DEFLECTION = Constraint("deflection_rms_max_m", "<=", 0.0088,
                        lambda r, lim: r.deflection_rms_m,
                        "RMS suspension deflection, m")


def test_the_rows_give_margins_excess_and_scaled_margins() -> None:
    """Each derivation by hand for a ``>=`` and a ``<=`` row, absolute and relative."""
    lim = Limits()
    low, high, travel, dlc, pressure = CONSTRAINTS
    assert [c.name for c in CONSTRAINTS] == list(STATISTICS[3:])
    assert low.margin(0.21, lim) == pytest.approx(0.01)  # m, value - limit
    assert high.margin(0.31, lim) == pytest.approx(0.01)  # m, limit - value
    assert high.relative_margin(0.31, lim) == pytest.approx(0.01 / 0.32)
    assert dlc.margin(0.12, lim) == pytest.approx(1 - 0.12 / 0.15)
    assert travel.margin(math.inf, lim) == -math.inf
    assert dlc.entry(0.15 * (1 - 5e-4), lim)["active"]
    assert not dlc.entry(0.14, lim)["active"]
    np.testing.assert_allclose(low.excess(np.array([0.19, 0.25]), lim), [0.01, -0.05])
    np.testing.assert_allclose(dlc.excess(np.array([0.2, np.nan]), lim), [0.05, 1e300])
    p = make_problem(fixed=FIXED, mass_nodes=6)
    r = responses(p.baseline, p.band_grid_kg[:3], p.road)
    t = 1e-4
    np.testing.assert_allclose(low.scaled(r, lim, t), r.static_height_m / 0.2 - 1 - t)
    np.testing.assert_allclose(dlc.scaled(r, lim, t), 1 - r.dlc / 0.15 - t)
    room = r.static_height_m - 0.12
    np.testing.assert_allclose(travel.scaled(r, lim, t),
                               (room * (1 - t) - 3 * r.deflection_rms_m) / 0.2)
    # the travel row's scaled margin changes sign where the travel ratio crosses 1 - t
    ratio = r.travel_ratio(0.12)
    assert np.all((travel.scaled(r, lim, t) >= 0) == (ratio <= 1 - t))
    with pytest.raises(ValueError, match="sense"):
        Constraint("x", "<", 1.0, lambda r, lim: r.dlc)
    with pytest.raises(ValueError, match="not a field of Limits"):
        make_problem(constraints=(*CONSTRAINTS, Constraint("x", "<=", "x_max",
                                                           lambda r, lim: r.dlc)))
    with pytest.raises(ValueError, match="distinct"):
        make_problem(constraints=(*CONSTRAINTS, CONSTRAINTS[0]))


@pytest.mark.slow
def test_a_sixth_constraint_added_in_one_place_reaches_every_use(tmp_path) -> None:
    """One row more in the problem's table: evaluate reports it, the optimiser keeps it,
    NSGA-II counts it, compare's violated probabilities and verify's statistics include it,
    and the reports list it."""
    plain = make_problem(fixed=FIXED, mass_nodes=6, road=ROAD)
    p = make_problem(fixed=FIXED, mass_nodes=6, road=ROAD,
                     constraints=(*CONSTRAINTS, DEFLECTION))
    name = DEFLECTION.name
    assert p.statistic_names == (*STATISTICS, name)
    # evaluate: the worst RMS deflection over the band grid and every corner
    base = evaluate_params(p, p.baseline)
    direct = responses(p.baseline, p.band_grid_kg, p.road).deflection_rms_m.max()
    assert base.statistics[name] == pytest.approx(direct, rel=1e-12)
    assert base.constraints[name] == {"value": base.statistics[name], "limit": 0.0088,
                                      "margin": 1 - base.statistics[name] / 0.0088,
                                      "active": False}
    assert base.constraints[name]["margin"] > 0  # Table 1 meets it
    # the optimiser: without the row its optimum violates the limit, with it meets it
    free = optimize(plain, starts=1)
    assert evaluate(p, free.design).constraints[name]["margin"] < 0
    res = optimize(p, starts=1)
    assert res.success and res.best.constraints[name]["margin"] >= 0
    assert res.best.constraints[name]["active"]  # it is what holds the optimum back
    assert res.fun >= free.fun
    assert res.to_dict()["constraints"][name] == res.best.constraints[name]
    # the optimiser's constraint vector and the NSGA-II adapter count its 4 corners
    ev = ScaledEvaluator(p, 1e-4)
    n_masses = ev.constraint_masses_kg.size
    assert ev.values(ev.z_of(res.x))[1].size == ev.n_constraints == 6 * 4 * n_masses
    assert FrontProblem(ev).n_ieq_constr == 5 * 4 * n_masses  # all but the DLC
    # compare: the truth's violated probability of the row (against a dense grid: the
    # probability of the cells whose mass violates it), and its margins
    lo, hi = p.distribution.support
    m = np.linspace(lo, hi, 4001)
    cells = np.asarray(p.distribution.cdf(np.concatenate([[lo], 0.5 * (m[1:] + m[:-1]), [hi]])))
    tighter = make_problem(fixed=FIXED, mass_nodes=6, road=ROAD, constraints=(
        *CONSTRAINTS, dataclasses.replace(DEFLECTION, limit=0.008)))
    for problem, params, limit in ((p, p.params_for(free.design), 0.0088),
                                   (tighter, p.baseline, 0.008)):
        vp = violated_probability(problem, params)
        assert set(vp) == {*STATISTICS[3:], name}
        over = responses(params, m, p.road).deflection_rms_m.max(axis=1) > limit
        dense = float(np.sum(np.diff(cells)[over]))
        assert vp[name] == pytest.approx(dense, abs=1e-3)
        assert vp[name] > 0.3  # all of it (the free optimum), the heavy half (Table 1)
    cmp = compare(p, {"real": load_distribution("real")}, starts=1)
    real = cmp.to_dict()["optima"]["real"]["under_real"]
    assert name in real["constraints"] and name in real["violated_probability"]
    # verify: both models' statistics include it (the linear one at the sampled masses)
    check = verify(p, {"optimum": p.params_for(res.design)}, 2, window_s=10.0, settle_s=2.0)
    d = check.designs["optimum"]
    assert d.linear[name] == pytest.approx(
        responses(p.params_for(res.design), check.masses_kg, p.road).deflection_rms_m.max(),
        rel=1e-12)
    assert d.nonlinear[name] == pytest.approx(d.linear[name], rel=0.1)
    assert name in check.to_dict()["optimum"]["relative_difference"]
    # the reports list it
    write_files(tmp_path / "run", run_report(res, "busuq design run", check))
    report = (tmp_path / "run" / "report.md").read_text()
    assert report.count(name) >= 3  # statistics, constraints, nonlinear check
    write_files(tmp_path / "compare", compare_report(cmp, "busuq design compare"))
    assert name in (tmp_path / "compare" / "report.md").read_text()
