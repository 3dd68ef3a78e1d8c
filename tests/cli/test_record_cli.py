"""``busuq record`` and ``busuq play``: files, masses, errors (exit 2, nothing left behind)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from busuq.cli import main
from busuq.commands import play
from busuq.envs.recording import TIMELINE, run_entity
from busuq.envs.roads import sine_road
from busuq.envs.simulate import simulate
from busuq.uq import load_distribution


def _static(path: Path, entity: str) -> dict:
    out = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path == entity and chunk.is_static:
            rb = chunk.to_record_batch()
            for n in rb.schema.names:
                if not n.startswith("rerun."):
                    v = rb.column(n).to_pylist()[-1]
                    out[n] = v[0] if isinstance(v, list) and len(v) == 1 else v
    return out


def _series(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    ts, vs = [], []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path == entity and not chunk.is_static:
            rb = chunk.to_record_batch()
            ts.append(rb.column(TIMELINE).cast(pa.int64()).to_numpy())
            vs.append(np.array(rb.column("Scalars:scalars").to_pylist(), float))
    t = np.concatenate(ts)
    order = np.argsort(t)
    return t[order], np.concatenate(vs)[order]


def test_record_sine_json(tmp_path, capsys):
    out = tmp_path / "runs.rrd"
    rc = main(["record", "--dist", "real", "--samples", "3", "--seed", "7", "--road", "sine",
               "--amplitude-m", "0.05", "--frequency-hz", "1", "--duration-s", "0.3",
               "--rear-delay", "--speed-mps", "16.67", "--out", str(out), "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    want = load_distribution("real").sample(3, np.random.default_rng(7))
    np.testing.assert_array_equal(report["mass_kg"], want)
    assert report["out"] == str(out) and os.listdir(tmp_path) == ["runs.rrd"]
    # the file holds one subtree per sampled mass with the simulated values
    res = simulate(want, sine_road(0.05, 1.0, rear_delay_s=8.85 / 16.67), 0.3)
    for i, m in enumerate(want):
        root = "/" + run_entity(i, m)
        assert _static(out, root)["mass_kg"] == m
        t, v = _series(out, f"{root}/series/wheel_load_n")
        np.testing.assert_array_equal(t, np.round(res.time_s[::10] * 1e9))
        np.testing.assert_array_equal(v, res["wheel_load_n"][i, ::10])
    prop = _static(out, "/__properties/runs")
    assert prop["road_speed_mps"] == pytest.approx(16.67)
    assert prop["display_rate_hz"] == pytest.approx(100.0)


def test_same_seed_same_recording_values(tmp_path, capsys):
    args = ["record", "--dist", "ass1", "--samples", "2", "--seed", "11", "--duration-s", "0.1",
            "--road", "iso8608", "--iso-class", "C", "--json"]
    assert main([*args, "--out", str(tmp_path / "a.rrd")]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main([*args, "--out", str(tmp_path / "b.rrd")]) == 0
    b = json.loads(capsys.readouterr().out)
    assert a["mass_kg"] == b["mass_kg"] and a["road"] == b["road"]
    root = "/" + run_entity(1, a["mass_kg"][1])
    for q in ("cg_accel_mps2", "deflection_m", "spring_pressure_pa"):
        np.testing.assert_array_equal(_series(tmp_path / "a.rrd", f"{root}/series/{q}")[1],
                                      _series(tmp_path / "b.rrd", f"{root}/series/{q}")[1])


def test_record_from_a_distribution_file(tmp_path, capsys):
    from busuq.uq import Normal, save_distribution

    dist_file = tmp_path / "n.json"
    save_distribution(Normal(14_000.0, 500.0), dist_file)
    out = tmp_path / "n.rrd"
    rc = main(["record", "--dist", str(dist_file), "--samples", "1", "--duration-s", "0.05",
               "--display-rate-hz", "0", "--out", str(out), "--json"])
    assert rc == 0
    m = json.loads(capsys.readouterr().out)["mass_kg"][0]
    assert m == Normal(14_000.0, 500.0).sample(1, np.random.default_rng(0))[0]
    t, _ = _series(out, f"/{run_entity(0, m)}/series/cg_accel_mps2")
    assert t.size == 51  # every physics step


@pytest.mark.parametrize(("argv", "message"), [
    (["--samples", "0"], "--samples=0 is outside the allowed range [1, inf)"),
    (["--samples", "-3"], "--samples=-3 is outside the allowed range [1, inf)"),
    (["--dist", "nosuchdist"], "nosuchdist"),
    (["--duration-s", "0"], "--duration-s"),
    (["--display-rate-hz", "-5"], "--display-rate-hz"),
])
def test_bad_input_one_line_exit_2_no_file(tmp_path, capsys, argv, message):
    out = tmp_path / "x.rrd"
    rc = main(["record", *argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("busuq record: error:") and message in err
    assert os.listdir(tmp_path) == []


def test_unwritable_out_exit_2(tmp_path, capsys):
    (tmp_path / "afile").write_text("not a folder")
    rc = main(["record", "--samples", "1", "--out", str(tmp_path / "afile" / "x.rrd")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "--out" in err
    rc = main(["record", "--samples", "1", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "directory" in err
    assert os.listdir(tmp_path) == ["afile"]


def test_missing_distribution_file_exit_2(tmp_path, capsys):
    rc = main(["record", "--dist", str(tmp_path / "none.json"), "--out", str(tmp_path / "x.rrd")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------- play
@pytest.fixture(scope="module")
def small_rrd(tmp_path_factory):
    from busuq.envs.recording import record_runs

    res = simulate([12_000.0], sine_road(0.02, 1.0), 0.05)
    return record_runs(res, tmp_path_factory.mktemp("play") / "small.rrd")


def test_play_without_display(small_rrd, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rc = main(["play", str(small_rrd)])
    cap = capsys.readouterr()
    assert rc == 0
    assert cap.err.count("\n") == 1 and "no display" in cap.err
    exe = play.rerun_executable()
    assert f"{exe} {small_rrd}" in cap.out and "--web" in cap.out


def test_play_uses_the_installed_rerun(small_rrd):
    exe = play.rerun_executable()
    proc = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and rr.__version__ in proc.stdout
    # the same executable accepts the file we would hand it
    proc = subprocess.run([exe, "rrd", "verify", str(small_rrd)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_play_with_display_runs_the_viewer_on_the_file(small_rrd, monkeypatch):
    calls = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(play.subprocess, "call", lambda argv: calls.append(argv) or 0)
    assert main(["play", str(small_rrd)]) == 0
    assert main(["play", "--web", str(small_rrd)]) == 0
    assert calls == [[play.rerun_executable(), str(small_rrd)],
                     [play.rerun_executable(), "--web-viewer", str(small_rrd)]]


def test_play_bad_files_exit_2(tmp_path, capsys):
    rc = main(["play", str(tmp_path / "missing.rrd")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "no such file" in err
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"this is not an rrd file at all" * 10)
    rc = main(["play", str(junk)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "not a readable rerun recording" in err
