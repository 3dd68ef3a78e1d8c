"""A controller user's workflow through ``busuq train`` and ``busuq evaluate``: strict JSON,
the default commands of a fresh install, outputs and types checked before any work,
folders of earlier runs, incomplete runs, refused options, progress, Ctrl-C and SIGTERM.

The recipe runs use a tiny stand-in for the ``active`` recipe (two buses, 0.3 s episodes,
a few fit steps) so that a whole DAgger run takes a second or two.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from busuq.cli import main

#: The tiny recipe: the ``active`` recipe's teacher replaced by the LQR, everything small.
TINY = {"teacher": "lqr", "teacher_options": {},
        "env_kwargs": {"action_mode": "active", "episode_duration_s": 0.3, "mass_dist": "real"},
        "n_envs": 2, "iterations": 2, "beta_decay": 0.6, "stride": 1, "fit_steps": 5,
        "batch_size": 32, "learning_rate": 1e-3, "final_learning_rate": 1e-4,
        "buffer_samples": 10_000, "heldout_episodes": 1, "hidden": (8,)}


def _tiny_recipe() -> dict:
    from busuq.learned import FeatureSpec

    return {**TINY, "features": FeatureSpec(sensor_history=2, action_history=1,
                                            mass_observer=True)}


@pytest.fixture
def tiny_recipe(monkeypatch):
    from busuq import recipes

    monkeypatch.setitem(recipes.RECIPES, "active", _tiny_recipe())
    return ["train", "--recipe", "active", "--seed", "0"]


def _strict(text: str):
    def refuse(token):
        raise ValueError(f"not strict JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


# --------------------------------------------------------------------- strict JSON
def test_recipe_training_json_is_strict_and_names_a_missing_value_null(tiny_recipe, tmp_path,
                                                                      capsys):
    """``--json`` after a complete run prints one strict JSON object (the student's W_k of
    iteration 0, where the teacher drives every bus, is null), and config.json is strict."""
    out = tmp_path / "run"
    assert main([*tiny_recipe, "--out", str(out), "--json"]) == 0
    printed = _strict(capsys.readouterr().out)
    saved = _strict((out / "config.json").read_text())
    assert printed == saved
    log = saved["training"]["log"]
    assert saved["training"]["complete"] and len(log) == 2
    assert log[0]["student_wk_rms_mps2"] is None  # no student drove in iteration 0
    assert log[1]["student_wk_rms_mps2"] > 0


def test_every_shipped_json_file_is_strict_json():
    import busuq.assets

    root = Path(busuq.assets.__file__).parent
    files = [*root.rglob("*.json"), *(Path(__file__).parents[2] / "docs").rglob("*.json")]
    assert len(files) >= 20
    for f in files:
        _strict(f.read_text(encoding="utf-8"))  # raises on NaN, Infinity


def test_emit_json_prints_nothing_when_the_object_cannot_be_written(capsys):
    from busuq.commands._common import emit_json

    with pytest.raises(TypeError):
        emit_json({"ok": 1, "bad": object()})
    assert capsys.readouterr().out == ""  # never half an object
    emit_json({"loss": float("nan")})
    assert _strict(capsys.readouterr().out) == {"loss": None}


# --------------------------------------------------------- a fresh install's defaults
def test_sb3_training_runs_with_its_default_progress_bar(tmp_path, capsys):
    """The documented SB3 command without --no-progress (SB3's bar needs rich and tqdm)."""
    d = tmp_path / "ppo"
    assert main(["train", "--algo", "ppo", "--timesteps", "64", "--n-envs", "2",
                 "--checkpoint-every", "64", "--out", str(d),
                 "--env-kwargs", '{"episode_duration_s": 0.2}',
                 "--hyperparams", '{"n_steps": 32, "policy_kwargs": {"net_arch": [8]}}']) == 0
    assert "saved" in capsys.readouterr().out
    assert (d / "model.zip").is_file() and list((d / "checkpoints").glob("step_*.zip"))
    assert _strict((d / "config.json").read_text())["complete"] is True


# ---------------------------------------------------- outputs and types checked first
@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if a training or an evaluation starts."""
    def refuse(*_a, **_k):
        raise AssertionError("work started before the arguments were checked")

    monkeypatch.setattr("busuq.distillation.Distiller.rollout", refuse)
    monkeypatch.setattr("busuq.training.train", refuse)
    # the env every evaluation steps (a class attribute: no module keeps the patched name)
    monkeypatch.setattr("busuq.envs.vector_env.BusAirSuspensionVectorEnv.reset", refuse)


@pytest.mark.parametrize("where, words", [
    ("file", ["--out", "is a file, not a folder"]),
    ("under_file", ["--out", "is a file, not a folder"]),
    ("proc", ["--out", "not writable"]),
])
@pytest.mark.parametrize("trainer", ["recipe", "sb3"])
def test_train_out_that_cannot_be_written_is_refused_before_any_work(
        where, words, trainer, tiny_recipe, no_work, tmp_path, capsys):
    f = tmp_path / "taken.txt"
    f.write_text("x")
    out = {"file": f, "under_file": f / "run", "proc": Path("/proc/busuq-no-such-run")}[where]
    argv = ([*tiny_recipe, "--out", str(out)] if trainer == "recipe" else
            ["train", "--algo", "ppo", "--timesteps", "64", "--out", str(out)])
    assert main(argv) == 2
    err = _one_line(capsys)
    assert all(w in err for w in words), err
    assert f.read_text() == "x"


@pytest.mark.parametrize("env_kwargs, words", [
    ('{"episode_duration_s": "1.0"}', ["episode_duration_s='1.0' s", "not a number"]),
    ('{"preview": "lookahead", "preview_distance_m": "6"}', ["preview_distance_m='6' m"]),
    ('{"speed_range_mps": ["8", 20]}', ["speed_range_mps[0]='8'"]),
])
def test_env_kwargs_numbers_given_as_text_are_refused_by_name(env_kwargs, words, no_work,
                                                               tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--algo", "ppo", "--timesteps", "64", "--out", str(out),
                 "--env-kwargs", env_kwargs]) == 2
    err = _one_line(capsys)
    assert all(w in err for w in words), err
    assert not out.exists()  # no checkpoints/ left behind


def test_evaluate_rrd_that_cannot_be_written_is_refused_before_evaluating(no_work, tmp_path,
                                                                         capsys):
    f = tmp_path / "taken.txt"
    f.write_text("x")
    for rrd in (f / "ev.rrd", "/proc/busuq-no-such.rrd", tmp_path):
        assert main(["evaluate", "--policy", "skyhook", "--episodes", "1",
                     "--rrd", str(rrd)]) == 2
        assert "--rrd" in _one_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.txt"]


# ------------------------------------------------------- a folder with an earlier run
def test_training_into_a_finished_run_is_refused_unless_resume_or_overwrite(
        tiny_recipe, tmp_path, capsys):
    out = tmp_path / "run"
    assert main([*tiny_recipe, "--out", str(out), "--json"]) == 0
    first = capsys.readouterr().out
    before = (out / "policy.pt").read_bytes()
    assert main([*tiny_recipe, "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert "holds a training run" in err and "--resume" in err and "--overwrite" in err
    assert (out / "policy.pt").read_bytes() == before
    # --resume of a finished run: nothing left to do, the same weights
    assert main([*tiny_recipe, "--out", str(out), "--resume", "--json"]) == 0
    assert _strict(capsys.readouterr().out)["training"] == _strict(first)["training"]
    a = torch.load(io.BytesIO(before), weights_only=True)
    b = torch.load(out / "policy.pt", weights_only=True)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert main([*tiny_recipe, "--out", str(out), "--resume", "--overwrite"]) == 2
    assert "exclude each other" in _one_line(capsys)
    (out / "checkpoints" / "stale.txt").write_text("old")
    assert main([*tiny_recipe, "--seed", "1", "--out", str(out), "--overwrite",
                 "--json"]) == 0
    cfg = _strict(capsys.readouterr().out)
    assert cfg["training"]["seed"] == 1 and not (out / "checkpoints" / "stale.txt").exists()
    # the SB3 trainer refuses the folder as well, before any work
    assert main(["train", "--algo", "ppo", "--timesteps", "64", "--out", str(out)]) == 2
    assert "holds a training run" in _one_line(capsys)


# ------------------------------------------------------------------ incomplete runs
def test_a_run_stopped_by_max_wall_s_is_evaluated_when_asked_or_finished_shorter(
        tiny_recipe, monkeypatch, tmp_path, capsys):
    from busuq import recipes

    monkeypatch.setitem(recipes.RECIPES, "active", {**_tiny_recipe(), "iterations": 3})
    out = tmp_path / "run"
    assert main([*tiny_recipe, "--out", str(out), "--max-wall-s", "1e-9"]) == 0
    assert "incomplete: 1 of 3 iterations" in capsys.readouterr().out
    ev = ["evaluate", "--policy", str(out), "--episodes", "2", "--duration-s", "0.2"]
    assert main(ev) == 2
    err = _one_line(capsys)
    assert "incomplete training run" in err and "--allow-incomplete" in err
    assert main([*ev, "--allow-incomplete", "--json"]) == 0
    rep = _strict(capsys.readouterr().out)
    assert rep["incomplete_training"] == {"iterations_done": 1, "iterations": 3}
    assert main([*ev, "--allow-incomplete"]) == 0
    assert "incomplete training run: 1 of 3 iterations" in capsys.readouterr().out
    # resumed with fewer iterations: it ends there, complete, and evaluates plainly
    assert main([*tiny_recipe, "--out", str(out), "--resume", "--iterations", "2",
                 "--json"]) == 0
    tr = _strict(capsys.readouterr().out)["training"]
    assert tr["complete"] and tr["iterations_done"] == 2 and tr["iterations"] == 2
    assert main([*ev, "--json"]) == 0
    assert "incomplete_training" not in _strict(capsys.readouterr().out)
    assert main([*tiny_recipe, "--out", str(out), "--resume", "--iterations", "1"]) == 2
    assert "below the 2 iterations" in _one_line(capsys)
    assert main(["evaluate", "--study", "benchmark", "--out", str(tmp_path / "b"),
                 "--allow-incomplete"]) == 2
    assert "--allow-incomplete" in _one_line(capsys)


def test_recipe_help_lists_max_wall_s(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--max-wall-s, --resume, --overwrite" in text
    assert "--recipe: after the iteration that passes it" in text


# ------------------------------------------------------------ options not ignored
@pytest.mark.parametrize("argv, words", [
    (["--policy", "preview_lqr", "--preview", "wheelbase", "--preview-distance-m", "8"],
     ["--preview-distance-m=8 m", "lookahead preview only", "'wheelbase'"]),
    (["--policy", "preview_lqr", "--preview", "none", "--preview-points", "5"],
     ["--preview-points=5", "preview='none'"]),
    (["--policy", "mpc_active", "--preview-distance-m", "8"],
     ["--preview-distance-m", "preview='none'"]),
    (["--policy", "passive", "--rrd-episodes", "2"], ["--rrd-episodes=2", "--rrd FILE"]),
    (["--study", "benchmark", "--out", "b", "--preview", "wheelbase",
      "--preview-distance-m", "8"], ["--preview-distance-m", "lookahead"]),
    (["--study", "benchmark", "--out", "b", "--preview", "none", "--preview-points", "4"],
     ["--preview-points"]),
    (["--study", "robustness", "--out", "b", "--rrd-episodes", "2"], ["--rrd-episodes"]),
])
def test_options_that_would_not_apply_are_refused(argv, words, no_work, tmp_path,
                                                 monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "--episodes", "20", *argv]) == 2
    err = _one_line(capsys)
    assert all(w in err for w in words), err
    assert list(tmp_path.iterdir()) == []


def test_preview_options_that_apply_reach_the_output(capsys):
    assert main(["evaluate", "--policy", "preview_lqr", "--preview", "wheelbase",
                 "--preview-points", "5", "--episodes", "1", "--duration-s", "0.2",
                 "--json"]) == 0
    assert _strict(capsys.readouterr().out)["options"] == {"preview": "wheelbase",
                                                           "preview_points": 5}


# ------------------------------------------------------------------- observability
def test_evaluate_shows_its_progress_in_episodes_unless_json(capsys):
    assert main(["evaluate", "--policy", "skyhook", "--episodes", "3",
                 "--duration-s", "0.2"]) == 0
    err = capsys.readouterr().err
    assert "evaluate skyhook" in err and "6/6" in err and "episode" in err  # + passive
    assert main(["evaluate", "--policy", "skyhook", "--episodes", "3", "--duration-s", "0.2",
                 "--json"]) == 0
    assert capsys.readouterr().err == ""


def test_recipe_training_says_what_it_does_from_the_start(tiny_recipe, monkeypatch, tmp_path,
                                                          capsys):
    from busuq.distillation import Distiller

    seen: list[str] = []
    rollout = Distiller.rollout

    def spy(self, seeds, *a, **k):
        if len(seeds) == 2 and not seen:  # the first training rollout
            seen.append(capsys.readouterr().out)
        return rollout(self, seeds, *a, **k)

    monkeypatch.setattr(Distiller, "rollout", spy)
    assert main([*tiny_recipe, "--out", str(tmp_path / "run")]) == 0
    rest = capsys.readouterr().out
    assert "training: lqr teaches a sensor policy, 2 DAgger iterations" in seen[0]
    assert "iteration 1 of 2:" in seen[0]  # before its first episode runs
    assert "iteration 1 of 2 done" in rest and "to go" in rest
    assert "iteration 2 of 2 done" in rest and "finished" in rest


def test_ctrl_c_in_training_is_one_line_exit_130_and_keeps_the_checkpoint(
        tiny_recipe, monkeypatch, tmp_path, capsys):
    from busuq import recipes
    from busuq.distillation import Distiller

    monkeypatch.setitem(recipes.RECIPES, "active", {**_tiny_recipe(), "iterations": 3})
    calls = []
    rollout = Distiller.rollout

    def interrupt_in_the_second_iteration(self, seeds, *a, **k):
        calls.append(seeds[0])
        if len([s for s in calls if s < 1_000_000_000]) == 2:
            raise KeyboardInterrupt
        return rollout(self, seeds, *a, **k)

    monkeypatch.setattr(Distiller, "rollout", interrupt_in_the_second_iteration)
    out = tmp_path / "run"
    assert main([*tiny_recipe, "--out", str(out)]) == 130
    err = _one_line(capsys)
    assert err.startswith("busuq train: interrupted") and "--resume" in err
    assert str(out / "checkpoints") in err and (out / "checkpoints" / "state.pt").is_file()
    assert _strict((out / "config.json").read_text())["training"]["iterations_done"] == 1


def _python(code: str, cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(proc: subprocess.Popen, needle: str, stream: str = "stderr",
              timeout: float = 120.0) -> str:
    """Read ``stream`` until ``needle`` appears (the process still running)."""
    import selectors

    pipe = getattr(proc, stream)
    os.set_blocking(pipe.fileno(), False)
    sel = selectors.DefaultSelector()
    sel.register(pipe, selectors.EVENT_READ)
    seen, t0 = "", time.monotonic()
    while needle not in seen:
        assert time.monotonic() - t0 < timeout, seen[-2000:]
        assert proc.poll() is None, seen[-2000:]
        if sel.select(timeout=0.5):
            seen += pipe.read() or ""
    return seen


def test_sigint_in_evaluate_is_one_line_and_exit_130(tmp_path):
    proc = _python("""
        import sys
        from busuq.cli import main
        sys.exit(main(["evaluate", "--policy", "mpc_active", "--episodes", "256"]))
    """, tmp_path)
    try:
        _wait_for(proc, "episode")  # the progress bar: evaluating
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == "busuq evaluate: interrupted"


_TINY_SUBPROCESS = """
    import sys
    from busuq import recipes
    from busuq.learned import FeatureSpec
    recipes.RECIPES["active"] = {**%r, "iterations": %d,
        "features": FeatureSpec(sensor_history=2, action_history=1, mass_observer=True)}
"""


def test_sigint_in_training_keeps_the_checkpoint_and_resume_finishes(tmp_path):
    out = tmp_path / "run"
    proc = _python(_TINY_SUBPROCESS % (TINY, 40) + f"""
    from busuq.cli import main
    sys.exit(main(["train", "--recipe", "active", "--out", {str(out)!r}]))
    """, tmp_path)
    try:
        _wait_for(proc, "iteration 2 of 40 done", "stdout")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err[-2000:]
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 1, err[-2000:]
    assert lines[0].startswith("busuq train: interrupted; the last checkpoint is kept")
    cfg = _strict((out / "config.json").read_text())["training"]
    rows = (out / "progress.csv").read_text().splitlines()[1:]
    assert cfg["iterations_done"] == len(rows) >= 2 and not cfg["complete"]


def test_sigterm_while_resuming_leaves_config_and_progress_in_agreement(tmp_path):
    """SIGTERM between the files of an iteration (here: right after progress.csv) waits
    until all of them are written; config.json never says fewer iterations."""
    out = tmp_path / "run"
    first = _python(_TINY_SUBPROCESS % (TINY, 4) + f"""
    from busuq.recipes import train_recipe
    train_recipe("active", out={str(out)!r}, max_wall_s=0.0)
    """, tmp_path)
    assert first.wait(timeout=300) == 0, first.stderr.read()[-2000:]
    assert _strict((out / "config.json").read_text())["training"]["iterations_done"] == 1
    resumed = _python(_TINY_SUBPROCESS % (TINY, 4) + f"""
    import os, signal
    import busuq.distillation as d
    write = d._write_progress

    def write_then_sigterm(path, rows):
        write(path, rows)
        os.kill(os.getpid(), signal.SIGTERM)  # between progress.csv and config.json

    d._write_progress = write_then_sigterm
    from busuq.recipes import train_recipe
    train_recipe("active", out={str(out)!r}, resume=True)
    """, tmp_path)
    assert resumed.wait(timeout=300) == -signal.SIGTERM, resumed.stderr.read()[-2000:]
    cfg = _strict((out / "config.json").read_text())["training"]
    rows = (out / "progress.csv").read_text().splitlines()[1:]
    assert cfg["iterations_done"] == len(rows) == 2


# ------------------------------------------------------------------ the mass study
def test_mass_study_runs_for_one_recipe(monkeypatch, tmp_path, capsys):
    seen = {}

    def fake(out, **kw):
        seen.update(kw)
        return {"wall_s": 0.0}

    monkeypatch.setattr("busuq.studies.mass_study.mass_study", fake)
    assert main(["evaluate", "--study", "mass", "--out", str(tmp_path / "o"),
                 "--recipes", "active"]) == 0
    assert seen["recipes"] == ("active",)
    assert main(["evaluate", "--study", "mass", "--out", str(tmp_path / "o"),
                 "--recipes", "active,bogus"]) == 2
    assert "'bogus'" in _one_line(capsys)
    assert main(["evaluate", "--policy", "passive", "--recipes", "active"]) == 2
    assert "--recipes" in _one_line(capsys)


def test_mass_study_result_has_no_nan(tmp_path):
    from busuq.studies.mass_study import _write_outputs

    res = {"episodes": 20, "seed": 1, "reset_seeds": [0, 1], "n_resamples": 100,
           "decile_mass_kg": [[1.0, 2.0]] * 10,
           "recipes": {"active": {"x": {"wk_change": {"value": np.nan, "low": 0, "high": 0},
                                        "wheel_load_change": {"value": 0, "low": 0, "high": 0},
                                        "wk_change_deciles": [{"value": 1.0, "low": 0.0,
                                                               "high": 2.0}] * 10,
                                        "terminated": 0}}}}
    _write_outputs(tmp_path, res)
    got = _strict((tmp_path / "mass_study.json").read_text())
    assert got["recipes"]["active"]["x"]["wk_change"]["value"] is None


# --------------------------------------------------- where the buses drive: speed, roads
def test_speed_range_and_road_classes_set_the_episodes(capsys):
    """``--speed-range`` and ``--road-classes`` reach the env: every episode's speed lies
    in the range and its class is one of those given (the output says which were used),
    and a fixed speed (LO = HI) is one speed."""
    from busuq.evaluation import eval_seeds, evaluate_policy

    assert main(["evaluate", "--policy", "sh_add", "--episodes", "6", "--duration-s", "0.2",
                 "--speed-range", "3:5", "--road-classes", "D,E", "--json"]) == 0
    out = _strict(capsys.readouterr().out)
    assert out["speed_range_mps"] == [3.0, 5.0] and out["road_classes"] == ["D", "E"]
    # the same episodes, seen from the evaluator
    res = evaluate_policy("sh_add", seeds=eval_seeds(0, 6), env_kwargs={
        "speed_range_mps": (3.0, 5.0), "road_classes": ("D", "E"), "episode_duration_s": 0.2})
    assert np.all((res["speed_mps"] >= 3.0) & (res["speed_mps"] <= 5.0))
    assert set(res["road_class"]) <= {"D", "E"}
    from busuq.evaluation import summarize

    assert out["metrics"] == pytest.approx(summarize(res), rel=1e-12)  # the CLI ran them
    assert main(["evaluate", "--policy", "passive", "--episodes", "3", "--duration-s", "0.2",
                 "--speed-range", "6:6", "--json"]) == 0
    assert _strict(capsys.readouterr().out)["speed_range_mps"] == [6.0, 6.0]


@pytest.mark.parametrize("argv, words", [
    (["--policy", "sh_add", "--speed-range", "8:3"], ["--speed-range", "below min 8"]),
    (["--policy", "sh_add", "--speed-range", "0.5:8"], ["--speed-range[0]=0.5", "[1, 40]"]),
    (["--policy", "sh_add", "--speed-range", "fast"], ["--speed-range 'fast'", "LO:HI"]),
    (["--policy", "sh_add", "--road-classes", "A,Z"], ["--road-classes", "'Z'", "A,B,C"]),
    (["--policy", "semi_active_preview", "--speed-range", "3:8"],
     ["--speed-range '3:8'", "road memory", "LO >= 8 m/s"]),
    (["--study", "benchmark", "--out", "b", "--speed-range", "3:8"],
     ["--speed-range", "--study benchmark"]),
])
def test_bad_speed_ranges_and_road_classes_are_refused_before_any_work(
        argv, words, no_work, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "--episodes", "20", *argv]) == 2
    err = _one_line(capsys)
    assert all(w in err for w in words), err
    assert list(tmp_path.iterdir()) == []
