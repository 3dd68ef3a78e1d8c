"""The ``busuq estimate`` JSON contract and its error paths."""

import json

import numpy as np
import pytest

from busuq.cli import main
from busuq.estimation.logs import write_log
from busuq.estimation.simulate import simulate_batch


@pytest.fixture(scope="module")
def road_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("road")
    res = simulate_batch([12_500.0, 15_500.0, 18_500.0], 21, duration_s=360.0)
    for i, lg in enumerate(res.logs):
        write_log(lg, d / f"test{i:02d}.csv")
    return d


@pytest.fixture(scope="module")
def trip_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("trips")
    res = simulate_batch(
        [13_000.0, 14_500.0, 16_000.0], 22, duration_s=900.0, rate_hz=1.0, mode="telematics"
    )
    for i, lg in enumerate(res.logs):
        write_log(lg, d / f"trip{i:02d}.csv", with_mass=False)
    return d


def _json(capsys):
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    return json.loads(out[0])


def test_predict_json_contract(road_dir, capsys):
    f = road_dir / "test01.csv"
    assert main(["estimate", "predict", "--csv", str(f), "--json"]) == 0
    obj = _json(capsys)
    assert {"mass_kg", "method", "valid_s", "uncertainty_kg", "removed", "source"} <= set(obj)
    assert abs(obj["mass_kg"] / 15_500.0 - 1) < 0.05
    assert obj["method"] == "dnn" and obj["valid_s"] > 120 and obj["uncertainty_kg"] > 0
    assert set(obj["removed"]) == {"standstill", "braking", "gap", "short_run"}
    assert main(["estimate", "predict", "--csv", str(f), "--method", "rls", "--json"]) == 0
    assert _json(capsys)["method"] == "rls"


def test_predict_timeline_on_telematics(trip_dir, capsys):
    assert (
        main(["estimate", "predict", "--csv", str(trip_dir / "trip00.csv"), "--timeline", "--json"])
        == 0
    )
    obj = _json(capsys)
    assert len(obj["timeline"]) >= 2
    assert all({"start_s", "end_s", "mass_kg"} <= set(s) for s in obj["timeline"])


def test_predict_batch_table(road_dir, tmp_path, capsys):
    out = tmp_path / "table.csv"
    assert main(["estimate", "predict", "--logs", str(road_dir), "--out", str(out), "--json"]) == 0
    rows = _json(capsys)["rows"]
    assert len(rows) == 3
    lines = out.read_text().strip().splitlines()
    assert lines[0].startswith("source,mass_kg") and len(lines) == 4


def test_table_markdown_and_json(road_dir, capsys):
    assert main(["estimate", "table", "--logs", str(road_dir), "--json"]) == 0
    tab = _json(capsys)
    assert [r["true_mass_kg"] for r in tab["rows"]] == sorted(
        r["true_mass_kg"] for r in tab["rows"]
    )
    assert set(tab["summary"]) == {"dnn", "rls"}
    assert tab["markdown"].startswith("| log | true mass (kg)")
    for r in tab["rows"]:
        assert r["dnn_error_pct"] == pytest.approx(100 * (r["dnn_kg"] / r["true_mass_kg"] - 1))


def test_train_writes_versioned_model(road_dir, tmp_path, capsys):
    out = tmp_path / "bus7"
    assert (
        main(
            [
                "estimate",
                "train",
                "--logs",
                str(road_dir),
                "--out",
                str(out),
                "--crops",
                "1",
                "--epochs",
                "2",
                "--no-progress",
                "--json",
            ]
        )
        == 0
    )
    rep = _json(capsys)["report"]
    assert rep["kind"] == "calibrated" and rep["n_logs"] == 3
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["format"] == "busuq.estimation.model" and cfg["version"] == 1
    assert (out / "weights.pt").is_file() and (out / "normaliser.json").is_file()
    assert (
        main(
            [
                "estimate",
                "predict",
                "--model",
                str(out),
                "--csv",
                str(road_dir / "test00.csv"),
                "--json",
            ]
        )
        == 0
    )
    assert abs(_json(capsys)["mass_kg"] / 12_500 - 1) < 0.05


def test_fleet_writes_uq_distribution(trip_dir, tmp_path, capsys):
    import busuq.uq as uq

    out = tmp_path / "fleet.json"
    png = tmp_path / "fig9.png"
    argv = ["estimate", "fleet", "--logs", str(trip_dir), "--out", str(out), "--plot", str(png)]
    assert main(argv + ["--json"]) == 0
    cap = capsys.readouterr()
    assert "not calibrated" in cap.err  # the pretrained model: the user is told
    summ = json.loads(cap.out.strip())
    assert summ["n_trips"] == 3 and summ["n_segments"] >= 5 and summ["samples"] == "time"
    assert summ["mass_range_kg"] == [12_200.0, 20_000.0] and summ["calibrated"] is False
    obj = json.loads(out.read_text())
    assert obj["format"] == "busuq.distribution"
    kinds = {"histogram", "bounded_kde", "truncated_skewnorm", "histogram+atom",
             "bounded_kde+atom", "truncated_skewnorm+atom"}
    main_kind = obj["extra"]["main_kind"]
    assert set(obj["alternatives"]) == kinds - {main_kind}
    # the file says why: the criterion of every family, the main one the best
    crit = obj["extra"]["criteria"]
    assert set(crit) == kinds
    # the best by the criterion; a tie within 1e-9 (an atom fitted at probability 0 is its
    # family without it) goes to the family with fewer parameters
    top = max(v["cv_log_likelihood"] for v in crit.values())
    assert crit[main_kind]["cv_log_likelihood"] >= top - 1e-9
    tied = [k for k, v in crit.items() if v["cv_log_likelihood"] >= top - 1e-9]
    assert crit[main_kind]["n_params"] == min(crit[k]["n_params"] for k in tied)
    assert obj["goodness_of_fit"]["kind"] == main_kind
    d = uq.load_distribution(str(out))
    assert d.mean() == pytest.approx(summ["mean_kg"]) and d.support[0] >= 12_200.0
    assert float(d.cdf(12_199.999)) == 0.0 and d.support[1] <= 20_000.0
    for k in kinds - {main_kind}:
        alt = uq.load_distribution(str(out), kind=k)
        assert alt.support[0] >= 12_200.0 and alt.support[1] <= 20_000.0
    assert png.stat().st_size > 1000
    # the user fixes the family; one weight per segment; another range
    assert main(argv + ["--main", "truncated_skewnorm", "--samples", "segment", "--json",
                        "--mass-range", "12000:21000"]) == 0
    summ2 = json.loads(capsys.readouterr().out.strip())
    obj2 = json.loads(out.read_text())
    assert obj2["kind"] == "truncated" and summ2["selected_by"] == "user (--main)"
    assert obj2["extra"]["samples"] == "segment" and obj2["support"] == [12_000.0, 21_000.0]
    # three trips are too few trip means: a one-line error
    assert main(argv + ["--samples", "trip"]) == 2
    assert "only 3 trip mass estimates" in capsys.readouterr().err


@pytest.mark.parametrize("extra, match", [
    (["--mass-range", "20000:12200"], "lower bound must be below"),
    (["--mass-range", "1000:20000"], r"--mass-range\[0\]=1000.0 kg is outside the allowed"),
    (["--mass-range", "12200"], "expected LO:HI"),
    (["--no-atom", "--main", "histogram+atom"], "needs the atom"),
])
def test_fleet_option_errors_exit_2(trip_dir, tmp_path, capsys, extra, match):
    import re

    out = tmp_path / "f.json"
    assert main(["estimate", "fleet", "--logs", str(trip_dir), "--out", str(out)] + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(match, err[0]) and not out.exists()


def test_bad_log_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text(
        "time_s,speed_mps,motor_torque_nm,brake,accel_mps2\n0,1,2,0,0\n0.1,x,2,0,0\n0.2,1,2,0,0\n"
    )
    assert main(["estimate", "predict", "--csv", str(bad), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "bad.csv" in err[0] and "row 3" in err[0] and "speed_mps" in err[0] and "'x'" in err[0]
    assert "non-numeric" in err[0]


def test_other_input_errors_exit_2(tmp_path, road_dir, capsys):
    assert main(["estimate", "predict", "--csv", str(tmp_path / "nope.csv")]) == 2
    assert main(["estimate", "table", "--logs", str(tmp_path)]) == 2  # no csv files
    (tmp_path / "short.csv").write_text(
        "time_s,speed_mps,motor_torque_nm,brake,accel_mps2\n"
        + "\n".join(f"{0.1 * i:.1f},5.0,100,0,0.1" for i in range(200))
        + "\n"
    )
    assert main(["estimate", "predict", "--csv", str(tmp_path / "short.csv")]) == 2
    err = capsys.readouterr().err
    assert "min_valid_driving" in err
    assert (
        main(
            [
                "estimate",
                "train",
                "--logs",
                str(road_dir),
                "--out",
                str(tmp_path / "m"),
                "--crops",
                "-1",
            ]
        )
        == 2
    )
    assert not (tmp_path / "m").exists()
    np.testing.assert_equal(len(list(tmp_path.glob("*.json"))), 0)


def test_simulate_writes_readable_logs(tmp_path, capsys):
    from busuq.estimation.logs import read_log

    out = tmp_path / "sim"
    assert (
        main(
            [
                "estimate",
                "simulate",
                "--out",
                str(out),
                "--n",
                "2",
                "--duration-s",
                "200",
                "--loadings",
                "--bus-seed",
                "3",
            ]
        )
        == 0
    )
    files = sorted(out.glob("*.csv"))
    assert len(files) == 2
    assert [read_log(f).mass_kg for f in files] == [12_000.0, 20_000.0]
    assert main(["estimate", "simulate", "--out", str(out), "--n", "0"]) == 2
