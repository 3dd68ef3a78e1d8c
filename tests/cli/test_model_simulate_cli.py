"""The ``busuq model`` and ``busuq simulate`` command-line contracts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from busuq.cli import main
from busuq.envs.airspring import static_state
from busuq.envs.linear import modal_analysis
from busuq.envs.params import BusParams


def run_json(capsys, argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_model_json_contract(capsys) -> None:
    out = run_json(capsys, ["model", "--mass-kg", "15742", "--json"])
    assert out["mass_kg"] == 15742.0
    s = static_state(BusParams(), 15742.0)
    for axle, k in (("front", 0), ("rear", 2)):
        got = out["static"][axle]
        assert set(got) == {"height_m", "pressure_pa", "stiffness_n_per_m", "load_n",
                            "gauge_pressure_pa", "volume_m3", "spring_model"}
        assert got["height_m"] == pytest.approx(s.height_m[k])
        assert got["load_n"] == pytest.approx(s.load_n[k])
        assert got["gauge_pressure_pa"] == pytest.approx(s.load_n[k] / 0.042)
        assert got["volume_m3"] == pytest.approx(0.042 * s.height_m[k])
        assert got["spring_model"] == "closed"
    assert out["limits"] == []
    names = [m["name"] for m in out["modes"]]
    assert names == [m.name for m in modal_analysis(BusParams(), 15742.0)]
    assert len(names) == 7 and "bounce" in names
    for m in out["modes"]:
        assert set(m) == {"name", "frequency_hz", "natural_frequency_hz",
                          "undamped_frequency_hz", "damping_ratio"}


def test_model_human_table(capsys) -> None:
    assert main(["model", "--mass-kg", "12200"]) == 0
    text = capsys.readouterr().out
    assert "bounce" in text and "front" in text


def test_model_set_override_changes_the_answer(capsys) -> None:
    a = run_json(capsys, ["model", "--mass-kg", "15000", "--json"])
    b = run_json(capsys, ["model", "--mass-kg", "15000", "--json",
                          "--set", "front.air_spring.polytropic_index=1.4"])
    assert b["static"]["front"]["stiffness_n_per_m"] > a["static"]["front"]["stiffness_n_per_m"]
    assert b["static"]["rear"] == a["static"]["rear"]


def test_simulate_json_contract_and_files(capsys, tmp_path) -> None:
    csv, png = tmp_path / "run.csv", tmp_path / "run.png"
    out = run_json(capsys, ["simulate", "--mass-kg", "15742", "--road", "sine",
                            "--amplitude-m", "0.05", "--frequency-hz", "1", "--duration-s", "2",
                            "--rear-delay", "--speed-mps", "16.67", "--out", str(csv),
                            "--plot", str(png), "--json"])
    for key in ("max_abs", "rms"):
        assert set(out[key]) == {"cg_accel_mps2", "deflection_m", "wheel_load_n"}
    assert out["road"]["rear_delay_s"] == pytest.approx(8.85 / 16.67)
    table = np.genfromtxt(csv, delimiter=",", names=True)
    assert table.shape == (2001,)
    defl = np.stack([table[f"deflection_{c}_m"] for c in ("fl", "fr", "rl", "rr")], axis=1)
    assert np.max(np.abs(defl)) == pytest.approx(out["max_abs"]["deflection_m"], rel=1e-6)
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("road_args", [["--road", "iso8608", "--iso-class", "C"],
                                       ["--road", "bump", "--bump-height-m", "0.08"],
                                       ["--road", "paper-noise"]])
def test_simulate_other_roads(capsys, road_args) -> None:
    out = run_json(capsys, ["simulate", "--mass-kg", "15000", "--duration-s", "2", "--json",
                            *road_args])
    assert out["max_abs"]["cg_accel_mps2"] > 0


@pytest.mark.parametrize(("argv", "needle"), [
    (["--mass-kg", "4999"], "mass_kg=4999.0 kg is outside the allowed range"),
    (["--mass-kg", "40001"], "outside the allowed range [5000, 40000] kg"),
    (["--mass-kg", "15000", "--duration-s", "0"],
     "--duration-s=0.0 s is outside the allowed range (0, inf) s"),
    (["--mass-kg", "15000", "--road", "nowhere"], "invalid choice: 'nowhere'"),
    (["--mass-kg", "15000", "--amplitude-m", "-0.1"], "amplitude_m"),
    (["--mass-kg", "15000", "--road", "iso8608", "--iso-class", "Z"], "iso_class"),
    (["--mass-kg", "15000", "--road", "csv"], "--road csv needs --csv FILE"),
])
def test_simulate_errors_are_one_line_exit_2_nothing_written(capsys, tmp_path, argv,
                                                             needle) -> None:
    out = tmp_path / "x.csv"
    with pytest.raises(SystemExit) as e:  # argparse errors exit directly
        code = main(["simulate", *argv, "--out", str(out)])
        raise SystemExit(code)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err
    assert not out.exists()


def test_simulate_divergence_is_reported(capsys) -> None:
    code = main(["simulate", "--mass-kg", "20000", "--amplitude-m", "0.5", "--frequency-hz", "7",
                 "--duration-s", "3"])
    assert code == 3
    err = capsys.readouterr().err
    assert "diverged" in err and "corner" in err


def test_road_options_are_the_road_kinds_and_default_to_the_papers_speed(capsys) -> None:
    from busuq.commands._common import ROAD_CHOICES
    from busuq.envs.roads import PAPER_SPEED_MPS, PAPER_WHEELBASE_M, ROAD_KINDS, make_road

    assert ROAD_CHOICES == tuple(ROAD_KINDS)  # --road is make_road's kind
    out = run_json(capsys, ["simulate", "--mass-kg", "15000", "--duration-s", "0.5",
                            "--road", "bump", "--json"])
    assert out["road"]["speed_mps"] == PAPER_SPEED_MPS  # no --speed-mps: the paper's
    assert make_road(**out["road"]).describe() == out["road"]  # the road round-trips
    out = run_json(capsys, ["simulate", "--mass-kg", "15000", "--duration-s", "0.5",
                            "--rear-delay", "--json"])
    assert out["road"]["rear_delay_s"] == PAPER_WHEELBASE_M / PAPER_SPEED_MPS
