"""``busuq uq run`` / ``busuq uq paper``: JSON contract, PCE vs MC on the bus, campaigns."""

from __future__ import annotations

import json

import numpy as np
import pytest

from busuq.cli import main

SHORT = ["--duration-s", "1.0", "--no-progress", "--json"]


def run_json(capsys, argv: list[str]) -> dict:
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


def test_uq_run_json_contract(capsys) -> None:
    out = run_json(capsys, ["uq", "run", "--dist", "ass1", "--method", "mc", "--samples", "16",
                            "--seed", "3", "--road", "sine", "--amplitude-m", "0.05",
                            "--frequency-hz", "1", *SHORT])
    assert set(out["responses"]) == {"cg_accel_mps2", "deflection_m", "wheel_load_n"}
    for r in out["responses"].values():
        assert r["max_abs_mean"] > 0 and r["max_var"] > 0
        assert 0 <= r["t_max_abs_mean_s"] <= 1.0
    assert out["n_evaluations"] == 16 and out["corner"] == "fl"
    again = run_json(capsys, ["uq", "run", "--dist", "ass1", "--method", "mc", "--samples", "16",
                              "--seed", "3", *SHORT])
    assert again["responses"] == out["responses"]  # same seed, same numbers
    other = run_json(capsys, ["uq", "run", "--dist", "ass1", "--method", "mc", "--samples",
                              "16", "--seed", "4", *SHORT])
    assert other["responses"] != out["responses"]


@pytest.mark.slow
def test_pce_reproduces_monte_carlo_on_the_bus(capsys) -> None:
    """A 12-evaluation PCE against a 24-evaluation one and 4,096 Sobol samples.

    The sampled variance converges slowly from below here (512 points: -4.7 %, 2,048:
    -2.3 % on the deflection), so the sampled reference gets a 2 % band and the PCE's own
    convergence a 0.1 % one.
    """
    pce = run_json(capsys, ["uq", "run", "--dist", "real", "--method", "pce", "--samples",
                            "12", *SHORT])
    fine = run_json(capsys, ["uq", "run", "--dist", "real", "--method", "pce", "--samples",
                             "24", *SHORT])
    qmc = run_json(capsys, ["uq", "run", "--dist", "real", "--method", "qmc", "--samples",
                            "4096", *SHORT])
    assert pce["pce"]["degree"] == 11 and pce["pce"]["n_fit_evaluations"] == 12
    assert pce["pce"]["validation_method"] == "independent"
    assert pce["n_evaluations"] == 12 + pce["pce"]["n_validation"] == 32
    for name in pce["responses"]:
        a, b, c = pce["responses"][name], qmc["responses"][name], fine["responses"][name]
        assert a["max_abs_mean"] == pytest.approx(b["max_abs_mean"], rel=1e-3), name
        assert a["max_var"] == pytest.approx(b["max_var"], rel=2e-2), name
        assert a["max_abs_mean"] == pytest.approx(c["max_abs_mean"], rel=1e-4), name
        assert a["max_var"] == pytest.approx(c["max_var"], rel=1e-3), name
        assert pce["pce"]["validation_error"][name] < 1e-3
        assert "loo_error" not in pce["pce"]  # no standard LOO for a quadrature fit


def test_uq_run_rejection_sampler_and_outputs(capsys, tmp_path) -> None:
    out = run_json(capsys, ["uq", "run", "--dist", "real", "--samples", "12", "--sampler",
                            "rejection", "--out", str(tmp_path / "o"), *SHORT])
    assert 0.3 < out["mc"]["acceptance_rate"] <= 1.0
    stats = np.load(tmp_path / "o" / "statistics.npz")
    assert stats["mean"].shape == (1001, 3) and stats["mass_kg"].shape == (12,)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["responses"] == out["responses"]
    assert (tmp_path / "o" / "envelopes.png").stat().st_size > 10_000


def test_uq_run_reports_the_physical_range_and_truncates_on_request(capsys) -> None:
    from scipy import special, stats

    base = ["uq", "run", "--dist", "ass1", "--method", "pce", "--samples", "6", *SHORT]
    given = run_json(capsys, base)
    m = given["mass_kg"]
    outside = (special.ndtr((12_200 - 15_100) / 1510)
               + special.ndtr(-(20_000 - 15_100) / 1510))
    assert m["physical_range_kg"] == [12_200.0, 20_000.0] and m["mass_range_kg"] is None
    assert m["outside_physical_range_probability"] == pytest.approx(outside, rel=1e-9)
    assert m["mean"] == pytest.approx(15_100.0)  # propagated as given
    cut = run_json(capsys, base + ["--mass-range", "12200:20000"])
    tn = stats.truncnorm((12_200 - 15_100) / 1510, (20_000 - 15_100) / 1510, 15_100, 1510)
    c = cut["mass_kg"]
    assert c["mass_range_kg"] == [12_200.0, 20_000.0]
    assert c["truncated_probability"] == pytest.approx(outside, rel=1e-9)
    assert (c["mean"], c["std"]) == pytest.approx((tn.mean(), tn.std()), rel=1e-9)
    assert c["sample_min"] >= 12_200.0 and c["sample_max"] <= 20_000.0
    assert cut["responses"] != given["responses"]


@pytest.mark.parametrize(("argv", "needle"), [
    (["--mass-range", "1000:20000"], "--mass-range[0]=1000.0 kg is outside the allowed range"),
    (["--mass-range", "30000:40000", "--dist", "ass1"], "no probability in the range"),
    (["--mass-range", "a:b"], "must be numbers"),
    (["--dist", "nope"], "nope"),
    (["--method", "pce", "--samples", "4", "--degree", "9"], "degree"),
    (["--samples", "0"], "--samples=0"),
    (["--duration-s", "-2"], "--duration-s=-2.0 s is outside the allowed range (0, inf) s"),
    (["--workers", "2"], "need --campaign-dir"),
    (["--method", "pce", "--campaign-dir", "x"], "without"),
])
def test_uq_run_errors(capsys, argv, needle) -> None:
    assert main(["uq", "run", *argv, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err


@pytest.mark.slow
def test_campaign_serial_equals_dask_and_resumes(capsys, tmp_path) -> None:
    base = ["uq", "run", "--dist", "ass2", "--method", "mc", "--samples", "12",
            "--chunk-size", "4", "--seed", "5", "--road", "iso8608", "--iso-class", "C",
            "--road-per-sample", *SHORT]
    serial = run_json(capsys, [*base, "--campaign-dir", str(tmp_path / "s")])
    dask = run_json(capsys, [*base, "--campaign-dir", str(tmp_path / "d"), "--workers", "2"])
    assert serial["responses"] == dask["responses"]
    assert serial["mean_of_max_abs"] == dask["mean_of_max_abs"]
    assert serial["campaign"]["chunks"] == 3
    again = run_json(capsys, [*base, "--campaign-dir", str(tmp_path / "s"), "--resume"])
    assert again["campaign"]["skipped"] == 3 and again["campaign"]["computed"] == 0
    assert again["responses"] == serial["responses"]
    # a different seed must not silently mix with the chunks on disk
    bad = base.copy()
    bad[bad.index("5")] = "6"
    assert main([*bad, "--campaign-dir", str(tmp_path / "s"), "--resume"]) == 2


@pytest.mark.slow
def test_uq_paper_writes_every_artifact(capsys, tmp_path) -> None:
    out = run_json(capsys, ["uq", "paper", "--out", str(tmp_path), "--samples", "24",
                            "--pce-evaluations", "6", "--no-progress", "--json"])
    for fig in out["figures"]:
        assert (tmp_path / fig).stat().st_size > 10_000
    assert len(out["figures"]) == 6
    results = json.loads((tmp_path / "results.json").read_text())
    t4 = results["table4_pce"]
    assert set(t4) == {"cg_accel_mps2", "deflection_m", "wheel_load_n"}
    assert set(t4["cg_accel_mps2"]) == {"real", "ass1", "ass2"}
    re = t4["wheel_load_n"]["ass1"]["mvr_re"]
    assert re == pytest.approx((t4["wheel_load_n"]["ass1"]["mvr"]
                                - t4["wheel_load_n"]["real"]["mvr"])
                               / t4["wheel_load_n"]["real"]["mvr"])
    report = (tmp_path / "report.md").read_text()
    assert "cannot be reproduced" in report and "Table 4" in report
    # the assumptions beside Table 4, and the delayed case computed by the study
    assert "without subtracting the four unsprung masses (1,740 kg" in report
    assert "drives all four wheels in phase" in report
    delayed = results["rear_delay"]
    assert delayed["delay_s"] == pytest.approx(8.85 / 16.67)
    assert delayed["road"]["rear_delay_s"] == pytest.approx(8.85 / 16.67)
    assert set(delayed["table4_pce"]) == set(t4)
    for name in ("real", "ass1", "ass2"):  # the body pitches instead of heaving
        assert (delayed["table4_pce"]["cg_accel_mps2"][name]["mvr"]
                < t4["cg_accel_mps2"][name]["mvr"] / 3)
    peak = delayed["peak_cg_accel_mps2_at_real_mean"]
    from busuq.envs.roads import sine_road
    from busuq.envs.simulate import simulate

    for key, road in (("in_phase", sine_road(0.05, 1.0)),
                      ("rear_delay", sine_road(0.05, 1.0, rear_delay_s=8.85 / 16.67))):
        acc = simulate(np.array([peak["mass_kg"]]), road, 5.0)["cg_accel_mps2"]
        assert peak[key] == pytest.approx(np.max(np.abs(acc)), rel=1e-9)
        assert f"{peak[key]:.3g} m/s²" in report
    assert "PCE validation error, the relative generalisation error" in report
    assert "leave-one-out" not in report
    real = results["distributions"]["real"]
    assert real["outside_physical_range_probability"] == pytest.approx(0.0356, abs=1e-4)
    assert "outside 12,200-20,000 kg" in report and "as the paper did" in report


def test_uq_sobol_contract_and_invariants(capsys) -> None:
    out = run_json(capsys, ["uq", "sobol", "--samples", "40", "--duration-s", "1.0",
                            "--no-progress", "--json"])
    names = {"mass_kg", "damping_n_s_per_m", "tyre_stiffness_n_per_m", "free_pressure_pa"}
    assert set(out["inputs"]) == names and out["n_evaluations"] == 40
    for r in out["responses"].values():
        for kind in ("at_max_var", "aggregated"):
            s1, st = r[f"first_order_{kind}"], r[f"total_{kind}"]
            assert set(s1) == set(st) == names
            for n in names:
                assert -1e-9 <= s1[n] <= st[n] + 1e-9 <= 1 + 1e-9
            assert sum(s1.values()) <= 1 + 1e-6
    # with 10 % / 5 % / 5 % parameter scatter the sprung mass still dominates the wheel load
    assert out["responses"]["wheel_load_n"]["total_aggregated"]["mass_kg"] > 0.5


def test_uq_sobol_nearly_fixed_parameters_leave_the_mass_alone(capsys) -> None:
    """With the other inputs (nearly) fixed, the variance is the mass's alone: a check that
    the PCE does not leak variance into inputs that have none (needs a fit whose corrected
    leave-one-out error is small: 80 points, degree 3)."""
    out = run_json(capsys, ["uq", "sobol", "--samples", "80", "--duration-s", "1.0",
                            "--cv-damping", "0.001", "--cv-tyre", "0.001", "--cv-pressure",
                            "0.001", "--no-progress", "--json"])
    assert max(out["validation_error"].values()) < 0.05  # corrected LOO; standard ~5x lower
    assert out["validation_method"] == "corrected_loo"
    assert out["validation_error"] == out["corrected_loo_error"]
    for name, v in out["loo_error"].items():
        assert 0 < v < out["corrected_loo_error"][name]
    for r in out["responses"].values():
        assert r["total_aggregated"]["mass_kg"] > 0.99
        assert r["first_order_aggregated"]["damping_n_s_per_m"] < 0.01


def test_uq_sobol_errors(capsys) -> None:
    assert main(["uq", "sobol", "--cv-tyre", "0.5", "--no-progress"]) == 2
    assert "cv['tyre_stiffness_n_per_m']=0.5 must be in (0, 0.3]" in capsys.readouterr().err
    assert main(["uq", "sobol", "--samples", "5", "--no-progress"]) == 2
    assert "--samples=5" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["mc", "qmc"])
def test_full_rate_campaign_equals_the_run_without_one_bit_for_bit(capsys, tmp_path,
                                                                     method) -> None:
    """Same masses, same simulations (chunking and threads change nothing): with the series
    stored at every step in float64 the campaign's statistics are the run's, bit for bit;
    the default 10 ms float32 storage differs only by its grid and rounding."""
    base = ["uq", "run", "--dist", "real", "--method", method, "--samples", "40", "--seed",
            "5", *SHORT]
    plain = run_json(capsys, base)
    full = run_json(capsys, [*base, "--campaign-dir", str(tmp_path / "full"), "--chunk-size",
                             "16", "--record-every", "1"])
    assert full["campaign"]["chunks"] == 3 and full["campaign"]["series_dtype"] == "float64"
    assert full["responses"] == plain["responses"]
    assert full["mass_kg"] == plain["mass_kg"]
    coarse = run_json(capsys, [*base, "--campaign-dir", str(tmp_path / "coarse"),
                               "--chunk-size", "16"])
    assert coarse["campaign"]["series_dtype"] == "float32"
    assert coarse["campaign"]["record_dt_s"] == pytest.approx(0.01)
    for name, r in plain["responses"].items():
        c = coarse["responses"][name]
        # a maximum over the coarser grid can only be lower (up to float32 rounding)
        assert c["max_abs_mean"] <= r["max_abs_mean"] * (1 + 1e-6)
        assert c["max_abs_mean"] == pytest.approx(r["max_abs_mean"], rel=2e-3)
        assert round(c["t_max_abs_mean_s"] / 0.01) * 0.01 == pytest.approx(
            c["t_max_abs_mean_s"])  # on the stored grid


def test_uq_study_doctest_computes_the_ass2_truncation() -> None:
    """The module docstring's truncated probability of ass2 is computed, not quoted."""
    import doctest
    import math

    import busuq.studies.uq_study
    from busuq import uq
    from busuq.envs.params import MASS_RANGE_KG

    result = doctest.testmod(busuq.studies.uq_study)
    assert result.attempted > 0 and result.failed == 0
    _, cut = busuq.studies.uq_study.physical_mass_distribution(uq.load_distribution("ass2"))
    phi = 0.5 * math.erfc(-((MASS_RANGE_KG[0] - 15_100.0) / 3_020.0) / math.sqrt(2.0))
    assert cut == pytest.approx(phi, rel=1e-6)  # all of it below the lower bound


def test_pce_with_an_atom_expands_the_continuous_part_and_adds_the_atom(capsys, tmp_path):
    """A fleet file with 15 % of the buses empty: the PCE's mean and variance series against
    a direct 40-node Gauss-Legendre quadrature over the continuous part (no expansion) plus
    one simulation at the atom, combined by hand."""
    from busuq.envs import roads
    from busuq.studies.uq_study import BusResponseModel
    from busuq.uq import BoundedKDE, Mixture, PointMass, save_distribution

    cont = BoundedKDE(np.linspace(13_000.0, 19_500.0, 25), 600.0, 12_200.0, 20_000.0)
    dist = Mixture([PointMass(12_200.0), cont], [0.15, 0.85])
    path = tmp_path / "fleet.json"
    save_distribution(dist, path)
    out = run_json(capsys, ["uq", "run", "--dist", str(path), "--method", "pce", "--samples",
                            "10", "--road", "sine", "--amplitude-m", "0.05", "--frequency-hz",
                            "1", *SHORT])
    assert out["pce"]["atoms"] == [{"mass_kg": 12_200.0, "probability": pytest.approx(0.15)}]
    assert out["pce"]["continuous_probability"] == pytest.approx(0.85)
    assert out["mass_kg"]["mean"] == pytest.approx(dist.mean(), rel=1e-12)
    model = BusResponseModel(roads.SineRoad(0.05, 1.0), 1.0)
    u, w = np.polynomial.legendre.leggauss(40)
    m = np.concatenate([cont.ppf(0.5 * (u + 1.0)), [12_200.0]])
    wt = np.concatenate([0.85 * 0.5 * w, [0.15]])
    y = model(m[:, None])
    mean = np.tensordot(wt, y, axes=1)
    var = np.tensordot(wt, (y - mean) ** 2, axes=1)
    for j, name in enumerate(("cg_accel_mps2", "deflection_m", "wheel_load_n")):
        r = out["responses"][name]
        assert r["max_abs_mean"] == pytest.approx(np.abs(mean[:, j]).max(), rel=1e-4), name
        assert r["max_var"] == pytest.approx(var[:, j].max(), rel=1e-3), name
