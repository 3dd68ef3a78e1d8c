"""The benchmark on several buses (``realisms``): rows, the reality gap, resume after a kill."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import busuq.studies.benchmark as bm
from busuq.evaluation import shipped_policies
from busuq.studies.benchmark import (
    benchmark_entries,
    benchmark_files,
    bus_policy,
    reality_gap,
    run_benchmark,
)

POLICIES = ["skyhook", "clipped_lqr", "fake"]
KW = {"episodes": 20, "seed": 3, "duration_s": 0.3, "n_resamples": 200}


@pytest.fixture(scope="module")
def fake_shipped(tmp_path_factory):
    """Shipped policies with ``fake`` (two training runs: the shipped PPO policies) and its
    as-built twin ``fake_as_built`` (one run), as a trained pair would be shipped."""
    root = tmp_path_factory.mktemp("policies")
    shipped = shipped_policies()
    for k, name in enumerate(("ppo_semi_active", "ppo_semi_active_ass1")):
        shutil.copytree(shipped[name], root / "fake" / f"seed_{k}")
    shutil.copytree(shipped["ppo_semi_active_ass1"], root / "fake_as_built")
    out = {**shipped, "fake": root / "fake", "fake_as_built": root / "fake_as_built"}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(bm, "shipped_policies", lambda: dict(out))
        yield out


@pytest.fixture(scope="module")
def two_buses(fake_shipped, tmp_path_factory):
    out = tmp_path_factory.mktemp("two") / "out"
    res = run_benchmark(out, policies=POLICIES, realisms=["ideal", "as_built"], **KW)
    return out, res


def test_rows_on_the_bus_as_built(fake_shipped) -> None:
    """On the bus as built a model-based controller also runs its ideal design (a variant
    of its row), and a learned policy runs as its as-built twin under its own label."""
    ideal = benchmark_entries(["clipped_lqr", "skyhook", "fake"])
    built = benchmark_entries(["clipped_lqr", "skyhook", "fake"], realism="as_built")
    assert [e.label for e in ideal] == ["passive", "clipped_lqr", "skyhook", "fake"]
    assert [e.label for e in built] == ["passive", "clipped_lqr", "clipped_lqr[ideal design]",
                                        "skyhook", "fake"]
    assert {e.realism for e in built} == {"as_built"}
    assert built[2].options == {"design_realism": "ideal"} and built[2].variant_of == "clipped_lqr"
    assert built[1].options == {} and built[1].variant_of is None
    assert ideal[3].policy == "fake" and len(ideal[3].runs) == 2
    assert built[4].policy == "fake_as_built" and len(built[4].runs) == 1
    assert bus_policy("fake", "as_built") == "fake_as_built"
    assert bus_policy("semi_active", "as_built") in ("semi_active", "semi_active_as_built")
    assert bus_policy("lqr", "as_built") == "lqr" and bus_policy("fake", "ideal") == "fake"
    # the default rows: an as-built twin is no row of its own
    assert "fake_as_built" not in [e.label for e in benchmark_entries(realism="as_built")]
    # asked for design realisms: those rows on every bus, no variant rows
    rows = benchmark_entries(["clipped_lqr"], design_realisms=["ideal"], realism="as_built")
    assert [e.label for e in rows] == ["passive", "clipped_lqr[ideal design]"]
    assert rows[1].variant_of is None


@pytest.mark.parametrize("kwargs, match", [
    ({"realisms": ["ideal", "real"]}, r"realism='real' is not one of"),
    ({"realisms": ["as_built", "as_built"]}, "more than once"),
    ({"realisms": []}, "empty"),
    ({"workers": 0}, r"workers=0 .*\[1, 256\]"),
    ({"scheduler": "localhost:8786"}, "tcp://host:port"),
])
def test_bad_buses_and_cluster_options_are_refused(tmp_path, kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        run_benchmark(tmp_path, policies=["skyhook"], **{**KW, **kwargs})
    assert not (tmp_path / "runs").exists()


def test_two_bus_files_and_json_keys(two_buses) -> None:
    out, res = two_buses
    assert benchmark_files(["ideal", "as_built"]) == (
        "benchmark.json", "report.md", "reality_gap.png", "improvement_ideal.png",
        "deciles_ideal.png", "improvement_as_built.png", "deciles_as_built.png")
    for name in benchmark_files(["ideal", "as_built"]):
        assert (out / name).stat().st_size > 0, name
    text = (out / "benchmark.json").read_text()
    assert json.loads(text) == json.loads(json.dumps(res))  # strict JSON (no NaN)
    assert set(res) >= {"study", "settings", "episodes", "deciles", "buses", "reality_gap",
                        "machine", "wall_s", "executor"}
    assert "controllers" not in res and res["settings"]["realisms"] == ["ideal", "as_built"]
    labels = {b: [c["label"] for c in res["buses"][b]["controllers"]] for b in res["buses"]}
    assert sorted(labels["ideal"]) == sorted(["passive", *POLICIES])
    assert sorted(labels["as_built"]) == sorted(["passive", *POLICIES,
                                                 "clipped_lqr[ideal design]"])
    for bus, rows in res["buses"].items():
        assert [c["rank"] for c in rows["controllers"]] == list(range(1, len(rows["controllers"])
                                                                     + 1))
        assert {c["realism"] for c in rows["controllers"]} == {bus}
    assert sorted(p.name for p in (out / "runs" / "as_built").glob("*.json")) == sorted(
        f"{bm._slug(lab)}.json" for lab in labels["as_built"])
    md = (out / "report.md").read_text()
    assert "side by side" in md and "What modelling the bus buys" in md
    assert "## The ideal bus" in md and "## The bus as built" in md
    for name in benchmark_files(["ideal", "as_built"])[2:]:
        assert f"]({name})" in md
    assert not [p for p in out.rglob(".*")]


def _row(out: Path, bus: str, label: str) -> dict:
    folder = out / "runs" if bus == "ideal" else out / "runs" / bus
    return json.loads((folder / f"{bm._slug(label)}.json").read_text())["row"]


def _values(row: dict, metric: str) -> np.ndarray:
    return np.array([r["per_episode"][metric] for r in row["runs"]])


def test_the_reality_gap_from_the_per_episode_runs(two_buses) -> None:
    """Each gap is the change on the bus as built minus the change on the ideal bus, both
    recomputed from the run files; the ranks are those among the paired rows per bus."""
    out, res = two_buses
    gap = res["reality_gap"]["as_built"]
    assert [g["label"] for g in gap["rows"]] == [
        c["label"] for c in res["buses"]["as_built"]["controllers"]
        if c["label"] in POLICIES]
    p_id, p_ab = _row(out, "ideal", "passive"), _row(out, "as_built", "passive")
    for g in gap["rows"]:
        a, b = _row(out, "ideal", g["label"]), _row(out, "as_built", g["label"])
        for key, metric in (("wk_gap", "wk_accel_rms_mps2"),
                            ("wheel_load_gap", "wheel_load_rms_n")):
            want = (_values(b, metric).mean() / _values(p_ab, metric).mean()
                    - _values(a, metric).mean() / _values(p_id, metric).mean())
            iv = g[key]
            assert iv["value"] == pytest.approx(want, abs=1e-12), g["label"]
            assert iv["low"] <= iv["value"] <= iv["high"]
        assert g["wk_change_vs_passive"]["as_built"]["value"] - g["wk_change_vs_passive"][
            "ideal"]["value"] == pytest.approx(g["wk_gap"]["value"], abs=1e-12)
    by = {g["label"]: g for g in gap["rows"]}
    assert by["fake"]["policy"] == {"ideal": "fake", "as_built": "fake_as_built"}
    assert not by["fake"]["same_policy"]
    assert by["fake"]["training_runs"] == {"ideal": 2, "as_built": 1}
    assert by["clipped_lqr"]["designed_for_the_bus"] and not by["skyhook"][
        "designed_for_the_bus"]
    for bus in ("ideal", "as_built"):
        ranks = [by[lab]["rank"][bus] for lab in by]
        assert sorted(ranks) == [1, 2, 3]
        order = sorted(by, key=lambda lab: by[lab]["wk_change_vs_passive"][bus]["value"])
        assert [by[lab]["rank"][bus] for lab in order] == [1, 2, 3]
    (design,) = gap["ideal_design"]
    assert design["label"] == "clipped_lqr[ideal design]" and design["variant_of"] == "clipped_lqr"
    v, base = _row(out, "as_built", design["label"]), _row(out, "as_built", "clipped_lqr")
    m = "wk_accel_rms_mps2"
    buys = (_values(v, m).mean() - _values(base, m).mean()) / _values(p_ab, m).mean()
    assert design["modelling_buys"]["value"] == pytest.approx(buys, abs=1e-12)


def test_a_bus_against_itself_has_no_gap(two_buses) -> None:
    """The same runs as both buses: every gap and what modelling buys is exactly 0."""
    out, res = two_buses
    rows = [_row(out, "as_built", c["label"]) for c in res["buses"]["as_built"]["controllers"]]
    rows.sort(key=lambda r: r["label"] != "passive")
    stats = res["buses"]["as_built"]["controllers"]
    gap = reality_gap(rows, rows, stats, stats, n_resamples=200)
    assert len(gap["rows"]) == len(stats) - 1
    for g in gap["rows"]:
        for key in ("wk_gap", "wheel_load_gap"):
            assert g[key] == {"value": 0.0, "low": 0.0, "high": 0.0}, g["label"]
    rows2 = [dict(r, variant_of=None) for r in rows]
    for r in rows2:  # a variant equal to its base: modelling buys exactly 0
        if r["label"] == "clipped_lqr[ideal design]":
            r["runs"] = _row(out, "as_built", "clipped_lqr")["runs"]
    same = reality_gap(rows2, rows2, stats, stats, n_resamples=200)
    (d,) = same["ideal_design"]
    assert d["modelling_buys"] == {"value": 0.0, "low": 0.0, "high": 0.0}


def test_one_bus_keeps_the_one_bus_layout(tmp_path) -> None:
    res = run_benchmark(tmp_path, policies=["clipped_lqr"], realisms=["as_built"], **KW)
    assert "buses" not in res and "reality_gap" not in res
    assert [c["label"] for c in res["controllers"]].count("clipped_lqr[ideal design]") == 1
    assert all((tmp_path / n).exists() for n in benchmark_files(["as_built"]))
    assert "camera" not in (tmp_path / "report.md").read_text()  # no preview row here


def test_an_interrupted_benchmark_resumes_from_its_rows(two_buses, tmp_path,
                                                        monkeypatch) -> None:
    """Stopped after three rows (as by a kill: their run files are written), the next run
    evaluates only the others and gives the uninterrupted run's numbers."""
    _, full = two_buses
    real = bm._evaluate_entry
    calls = []

    def stops(*args, **kwargs):
        if len(calls) == 3:
            raise KeyboardInterrupt
        calls.append(args[0].label)
        return real(*args, **kwargs)

    monkeypatch.setattr(bm, "_evaluate_entry", stops)
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(tmp_path, policies=POLICIES, realisms=["ideal", "as_built"], **KW)
    assert len(list((tmp_path / "runs").rglob("*.json"))) == 3
    assert not any((tmp_path / n).exists() for n in benchmark_files(["ideal", "as_built"]))
    monkeypatch.setattr(bm, "_evaluate_entry", real)
    res = run_benchmark(tmp_path, policies=POLICIES, realisms=["ideal", "as_built"], **KW)
    cached = [c["label"] for b in res["buses"].values() for c in b["controllers"]
              if c["cached"]]
    assert sorted(cached) == sorted(calls)
    assert _numbers(res) == _numbers(full)


def _numbers(res: dict) -> dict:
    """The benchmark's numbers (changes, deciles, gaps), without timings."""
    out = {}
    for bus, b in res["buses"].items():
        for c in b["controllers"]:
            out[(bus, c["label"])] = (c["wk_change_vs_passive"], c["wheel_load_change_vs_passive"],
                                      c["deciles"], c["metrics"], c["rank"])
    out["gap"] = res["reality_gap"]
    return out


@pytest.mark.slow
def test_a_killed_benchmark_command_resumes(tmp_path) -> None:
    """``busuq evaluate --study benchmark`` killed (SIGKILL) once a row's run file is
    written; the command run again reuses the rows done and gives a fresh run's numbers."""
    args = ["evaluate", "--study", "benchmark", "--realism", "ideal,as_built", "--policies",
            "skyhook,sh_add,groundhook", "--episodes", "20", "--duration-s", "2",
            "--resamples", "200", "--json"]
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "busuq", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        t0 = time.time()
        while not list((out / "runs").rglob("*.json")) and time.time() - t0 < 120:
            time.sleep(0.1)
            if proc.poll() is not None:
                break
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    done = len(list((out / "runs").rglob("*.json")))
    assert done >= 1
    from busuq.cli import main

    assert main([*args, "--out", str(out)]) == 0
    again = json.loads((out / "benchmark.json").read_text())
    cached = sum(c["cached"] for b in again["buses"].values() for c in b["controllers"])
    assert cached >= min(done, 8)
    assert main([*args, "--out", str(tmp_path / "fresh"), "--no-resume"]) == 0
    fresh = json.loads((tmp_path / "fresh" / "benchmark.json").read_text())
    assert _numbers(again) == _numbers(fresh)


def test_observed_inputs_name_the_camera() -> None:
    from busuq.studies.benchmark import observed_inputs

    assert observed_inputs({"preview": "lookahead", "realism": "as_built"}) == (
        "sensors + camera preview 4.5-15 m (noise 3 mm, latency 50 ms)")
    assert observed_inputs({"preview": "lookahead", "preview_distance_m": 6.0,
                            "realism": "as_built"}) == (
        "sensors + camera preview 4.5-6 m (noise 3 mm, latency 50 ms)")
    assert observed_inputs({"preview": "lookahead"}) == "sensors + preview 6 m"
    assert observed_inputs({"preview": "wheelbase", "realism": "as_built"}) == (
        "sensors + wheelbase preview (noise 3 mm)")
