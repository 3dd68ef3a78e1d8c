"""The route memory's study (``busuq evaluate --study route``): rows, statistics, resume,
errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import busuq.studies.route_study as rs
from busuq.cli import main
from busuq.envs.routes import make_route
from busuq.evaluation import evaluate_policy
from busuq.route import example_change

SMALL = {"route": 16, "length_m": 300.0, "runs": 2, "eval_runs": 2, "change_runs": 1,
         "modes": ("semi_active",), "n_resamples": 200}


def _strict(text: str):
    def bad(c):
        raise ValueError(f"non-strict JSON constant {c}")

    return json.loads(text, parse_constant=bad)


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("route_study")
    return out, rs.route_study(out, **SMALL)


def test_the_study_writes_its_files_with_the_issues_keys(small_study):
    out, res = small_study
    for name in rs.ROUTE_FILES:
        assert (out / name).is_file()
    on_disk = _strict((out / "route_study.json").read_text())
    assert on_disk["semi_active"]["map_runs"] == [1, 2]
    semi = res["semi_active"]
    assert (semi["baseline"], semi["no_preview"], semi["preview_law"]) == (
        "sh_add", "clipped_lqr", "clipped_preview_lqr")
    for band in (semi, semi["slow"], semi["fast"]):
        assert len(band["map_gain_points"]) == 2
        for key in ("camera_gain_points", "map_gain_fraction", "map_gain_fraction_same_law"):
            assert key in band
    assert semi["change"]["runs_after_change"] == [0, 1]
    assert "active" not in res
    err = res["map_error"]
    assert list(err["same"]) == ["1", "2"] and list(err["changed"]) == ["0", "1"]
    for e in (*err["same"].values(), *err["changed"].values()):
        assert 0.0 < e["aligned_front_rms_m"] <= e["front_rms_m"] + 1e-12
        assert abs(e["frame_residual_m"]) <= 1.0
    assert "![learning curve](learning_curve.png)" in (out / "route_study.md").read_text()


def test_the_gains_are_the_differences_of_the_changes(small_study):
    _, res = small_study
    for band in (res["semi_active"], res["semi_active"]["slow"]):
        w = band["wk_change_percent"]
        assert band["camera_gain_points"]["value"] == pytest.approx(
            w["baseline"]["value"] - w["camera"]["value"], abs=1e-9)
        assert band["camera_gain_over_no_preview_points"]["value"] == pytest.approx(
            w["no_preview"]["value"] - w["camera"]["value"], abs=1e-9)
        last = band["map_wk_change_percent"][-1]["value"]
        assert band["map_gain_points"][-1]["value"] == pytest.approx(
            w["baseline"]["value"] - last, abs=1e-9)
        assert band["map_gain_fraction"] == pytest.approx(
            band["map_gain_points"][-1]["value"] / band["camera_gain_points"]["value"])
        for iv in (band["camera_gain_points"], *band["map_gain_points"]):
            assert iv["low"] <= iv["value"] <= iv["high"]
    c = res["semi_active"]["change"]
    assert c["points_behind_unchanged_road"] == pytest.approx(
        [x["value"] - c["wk_change_unchanged_road_percent"]["value"]
         for x in c["wk_change_percent"]])
    # the camera's preview is worth something to the same law on the as-built bus
    assert res["semi_active"]["camera_gain_over_no_preview_points"]["value"] > 0.0


def test_a_rollouts_whole_run_figure_is_the_evaluations(small_study):
    """The study's own loop against busuq.evaluation on the same buses: the same W_k RMS;
    the speed bands and the stretches partition what they should."""
    _, res = small_study
    route = make_route(16, length_m=300.0)
    changed, spans = example_change(route)
    kw = rs._env_kwargs(changed, "semi_active", None, False)
    seeds = res["eval_seeds"]
    roll = rs._rollout("sh_add", {}, kw, seeds, rs._stretches(changed, spans))
    ref = evaluate_policy("sh_add", seeds=seeds, env_kwargs=kw)
    np.testing.assert_allclose(rs._rms(roll, "all"), ref["per_episode"]["wk_accel_rms_mps2"],
                               rtol=1e-12)
    steps = {k: np.asarray(v) for k, v in roll["steps"].items()}
    assert np.all(steps["slow"] + steps["fast"] <= steps["all"])
    assert np.all(steps["slow"] > 0) and np.all(steps["fast"] > 0)
    assert np.all(steps["stretch"] > 0) and np.all(steps["stretch"] < steps["all"])
    wk2 = {k: np.asarray(v) for k, v in roll["wk2"].items()}
    assert np.all(wk2["slow"] + wk2["fast"] <= wk2["all"] + 1e-12)


def test_the_study_resumes_from_its_rollouts_and_refuses_other_settings(small_study,
                                                                        monkeypatch):
    out, res = small_study

    def no_work(*args, **kwargs):
        raise AssertionError("a cached rollout was computed again")

    monkeypatch.setattr(rs, "_rollout", no_work)
    again = rs.route_study(out, **SMALL)
    assert {k: v for k, v in again.items() if k != "wall_s"} == \
        {k: v for k, v in res.items() if k != "wall_s"}
    with pytest.raises(ValueError, match="other settings \\(eval_runs;"):
        rs.route_study(out, **{**SMALL, "eval_runs": 3})


@pytest.mark.parametrize("bad, words", [
    ({"runs": 0}, ["runs=0"]),
    ({"eval_runs": 1}, ["eval_runs=1"]),
    ({"modes": ("semi",)}, ["modes=", "semi_active"]),
    ({"curve_runs": (5,)}, ["curve_runs entry=5"]),
    ({"fleet_policy": "nope"}, ["fleet_policy='nope'"]),
    ({"length_m": 10.0}, ["length_m=10.0", "m"]),
    ({"route": "no_such_route.json"}, ["no_such_route.json"]),
])
def test_bad_arguments_are_refused_before_any_work(bad, words, tmp_path):
    with pytest.raises((ValueError, FileNotFoundError)) as exc:
        rs.route_study(tmp_path / "x", **{**SMALL, **bad})
    assert all(w in str(exc.value) for w in words), str(exc.value)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv, words", [
    (["--study", "route", "--out", "x", "--fleet-runs", "0"], ["runs=0"]),
    (["--study", "route", "--out", "x", "--curve-runs", "1,a"], ["--curve-runs"]),
    (["--study", "route", "--out", "x", "--policy", "sh_add"], ["--policy", "--modes"]),
    (["--study", "benchmark", "--out", "x", "--fleet-runs", "3"], ["--fleet-runs"]),
    (["--policy", "sh_add", "--route", "3"], ["--route", "--study route"]),
    (["--study", "route"], ["--out"]),
])
def test_the_cli_refuses_what_does_not_apply(argv, words, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and all(w in err for w in words), err
    assert not (tmp_path / "x").exists()
