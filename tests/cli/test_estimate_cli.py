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
    assert (
        main(
            [
                "estimate",
                "fleet",
                "--logs",
                str(trip_dir),
                "--out",
                str(out),
                "--plot",
                str(png),
                "--json",
            ]
        )
        == 0
    )
    summ = _json(capsys)
    assert summ["n_trips"] == 3 and summ["n_segments"] >= 5
    obj = json.loads(out.read_text())
    assert obj["format"] == "busuq.distribution" and obj["kind"] == "skewnorm"
    assert set(obj["alternatives"]) == {"normal", "kde", "histogram"}
    d = uq.load_distribution(str(out))
    assert 12_000 < d.mean() < 20_000
    assert uq.load_distribution(str(out), kind="normal").mean() == pytest.approx(
        summ["mean_kg"], rel=1e-9
    )
    assert png.stat().st_size > 1000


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
