"""The ``busuq design run|compare|pareto`` command-line contracts."""

from __future__ import annotations

import json
import os

import pytest

from busuq.cli import main
from busuq.design.evaluation import evaluate
from busuq.design.problem import STATISTICS, make_problem
from busuq.envs.params import load_preset

#: A cheap problem: two variables, 6 mass nodes, 2 starts (the contracts, not the optimum).
SMALL = ["--fix", "air_spring.free_pressure_pa=775000", "--fix",
         "air_spring.auxiliary_volume_m3=0", "--fix", "air_spring.free_height_m=0.3",
         "--mass-nodes", "6", "--starts", "2", "--no-progress"]
CONSTRAINT_KEYS = {"static_height_min_m", "static_height_max_m", "travel_ratio_max",
                   "dlc_worst", "gauge_pressure_max_pa"}


def run_json(capsys, argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_run_json_keys_files_and_preset(capsys, tmp_path) -> None:
    out_dir = tmp_path / "opt"
    out = run_json(capsys, ["design", "run", *SMALL, "--json", "--out", str(out_dir)])
    assert set(out["design"]) == {"air_spring.effective_area_m2", "damper.damping_n_s_per_m"}
    assert set(out["statistics"]) == set(STATISTICS)
    assert set(out["baseline"]["statistics"]) == set(STATISTICS)
    assert set(out["improvement"]) == {"objective", "wk_rms_mean_mps2", "wk_rms_std_mps2"}
    assert set(out["constraints"]) == CONSTRAINT_KEYS
    for c in out["constraints"].values():
        assert set(c) == {"value", "limit", "margin", "active"} and c["margin"] >= 0
    assert isinstance(out["evaluations"], int) and out["evaluations"] > 0
    assert out["wall_s"] > 0
    files = set(os.listdir(out_dir))
    assert {"design.json", "design.toml", "report.md", "comfort_pdf.png", "static_height.png",
            "margins.png", "convergence.png"} <= files
    assert not [f for f in files if f.startswith(".")]
    saved = json.loads((out_dir / "design.json").read_text())
    assert saved["design"] == out["design"]
    # the preset is the optimum: re-evaluated from the file, the same statistics
    params = load_preset(out_dir / "design.toml")
    assert params.front.damper.damping_n_s_per_m == out["design"]["damper.damping_n_s_per_m"]
    p = make_problem(params, fixed={"air_spring.free_pressure_pa": 775000,
                                    "air_spring.auxiliary_volume_m3": 0,
                                    "air_spring.free_height_m": 0.3}, mass_nodes=6)
    again = evaluate(p, out["design"]).statistics
    for k in STATISTICS:
        assert again[k] == pytest.approx(out["statistics"][k], rel=1e-12)
    # every other command takes it
    model = run_json(capsys, ["model", "--mass-kg", "16000", "--preset",
                              str(out_dir / "design.toml"), "--json"])
    assert model["static"]["front"]["spring_model"] == "closed"
    assert main(["design", "run", *SMALL, "--preset", str(out_dir / "design.toml")]) == 0
    assert "objective" in capsys.readouterr().out
    report = (out_dir / "report.md").read_text()
    assert "busuq design run" in report and "![" in report


@pytest.mark.slow
def test_default_problem_runs_and_is_feasible(capsys) -> None:
    out = run_json(capsys, ["design", "run", "--json", "--no-progress"])
    assert set(out["design"]) == {"air_spring.free_pressure_pa",
                                  "air_spring.effective_area_m2", "air_spring.free_height_m",
                                  "damper.damping_n_s_per_m",
                                  "air_spring.auxiliary_volume_m3"}
    assert all(c["margin"] >= 0 for c in out["constraints"].values())
    assert out["improvement"]["objective"] < -0.2


@pytest.mark.slow
def test_levelled_run_and_its_preset(capsys, tmp_path) -> None:
    out = run_json(capsys, ["design", "run", "--spring", "levelled", "--json", "--mass-nodes",
                            "8", "--starts", "3", "--no-progress", "--out", str(tmp_path)])
    assert "air_spring.ride_height_m" in out["design"]
    assert "air_spring.free_pressure_pa" not in out["design"]
    s = out["statistics"]
    assert s["static_height_min_m"] == pytest.approx(s["static_height_max_m"])
    assert all(c["margin"] >= 0 for c in out["constraints"].values())
    params = load_preset(tmp_path / "design.toml")
    assert params.rear.air_spring.levelling
    assert params.rear.air_spring.ride_height_m == out["design"]["air_spring.ride_height_m"]
    model = run_json(capsys, ["model", "--mass-kg", "19000", "--preset",
                              str(tmp_path / "design.toml"), "--json"])
    assert model["static"]["front"]["height_m"] == pytest.approx(
        out["design"]["air_spring.ride_height_m"])


@pytest.mark.slow
def test_run_verify_reports_linear_and_nonlinear(capsys) -> None:
    out = run_json(capsys, ["design", "run", *SMALL, "--verify", "2", "--verify-iso-class",
                            "A", "--json"])
    v = out["verify"]
    for name in ("optimum", "baseline"):
        assert set(v[name]["linear"]) == set(STATISTICS) == set(v[name]["nonlinear"])
        assert abs(v[name]["relative_difference"]["wk_rms_mean_mps2"]) < 0.05
    assert len(v["masses_kg"]) == 2 and v["settings"]["iso_class"] == "A"


@pytest.mark.parametrize("extra, message", [
    (["--var", "damper.damping_n_s_per_m=9000:5000"], "inverted"),
    (["--var", "damper.damping=1:2"], "unknown parameter path"),
    (["--var", "air_spring.effective_area_m2=-1:0.05"], "valid range"),
    (["--var", "damper.damping_n_s_per_m=5000"], "LO:HI"),
    (["--band-hz", "40:0.1"], "inverted"),
    (["--mass-range", "abc"], "LO:HI"),
    (["--dist", "nosuch"], "unknown"),
    (["--preset", "no/such/preset.toml"], "no/such"),
    (["--set", "front.air_spring.free_pressure_pa=50000"], "baseline"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(capsys, tmp_path, extra, message) -> None:
    out_dir = tmp_path / "o"
    assert main(["design", "run", *SMALL, "--out", str(out_dir), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert not out_dir.exists() or not any(out_dir.iterdir())


def test_infeasible_problem_exit_3_nothing_written(capsys, tmp_path) -> None:
    out_dir = tmp_path / "o"
    assert main(["design", "run", *SMALL, "--dlc-max", "0.01", "--out", str(out_dir)]) == 3
    err = capsys.readouterr().err
    assert "infeasible" in err and "closest design" in err and "dlc_worst" in err
    assert not any(out_dir.iterdir())


def test_compare_json_contract(capsys, tmp_path) -> None:
    out = run_json(capsys, ["design", "compare", *SMALL, "--dists", "real,ass2", "--json",
                            "--out", str(tmp_path / "c")])
    assert set(out["optima"]) == {"real", "ass2"}
    for o in out["optima"].values():
        assert set(o["design"]) == {"air_spring.effective_area_m2",
                                    "damper.damping_n_s_per_m"}
        assert set(o["under_own"]) == {"statistics", "constraints"}
        assert set(o["under_real"]) == {"statistics", "constraints", "violated_probability"}
        assert set(o["under_real"]["statistics"]) == set(STATISTICS)
        assert set(o["under_real"]["violated_probability"]) == CONSTRAINT_KEYS
    assert out["optima"]["real"]["under_own"] == {
        k: out["optima"]["real"]["under_real"][k] for k in ("statistics", "constraints")}
    assert {"compare.json", "report.md", "compare_violation.png",
            "compare_static_height.png"} <= set(os.listdir(tmp_path / "c"))


def test_pareto_json_contract(capsys, tmp_path) -> None:
    out = run_json(capsys, ["design", "pareto", *SMALL, "--pop-size", "8", "--generations",
                            "3", "--json", "--out", str(tmp_path / "p")])
    assert out["front"]
    for f in out["front"]:
        assert {"design", "objective", "dlc_worst"} <= set(f)
    assert set(out["marks"]) == {"baseline", "single-objective optimum"}
    assert {"pareto.json", "report.md", "pareto.png"} <= set(os.listdir(tmp_path / "p"))


def test_cli_defaults_are_the_library_defaults() -> None:
    """Options not given are not passed on: the problem and the optimiser options the
    command builds from ``busuq design run`` are the library's defaults; the help shows the
    library's values and the choices are the library's."""
    import inspect

    from busuq.cli import build_parser
    from busuq.commands import design as cmd
    from busuq.commands._common import LibraryDefault
    from busuq.design.optimize import OPTIMIZERS, optimize
    from busuq.design.pareto import pareto
    from busuq.design.problem import MASS_RULES, MEASURES, SPRINGS, Problem
    from busuq.design.verify import verify
    from busuq.uq import load_distribution

    parser = build_parser()
    args = parser.parse_args(["design", "run"])
    ours = cmd._problem(args, load_distribution("real"))
    ref = make_problem()
    for f in ("spring", "variables", "limits", "road", "measure", "k", "quantile",
              "band_quantiles", "mass_nodes", "mass_rule", "mass_range_kg", "cut_probability",
              "constraints"):
        assert getattr(ours, f) == getattr(ref, f), f
    assert cmd._optimizer_options(args) == {}
    sig = {name: inspect.signature(f).parameters for name, f in
           (("optimize", optimize), ("pareto", pareto), ("verify", verify))}
    assert (str(args.starts), str(args.seed), str(args.tolerance), str(args.method)) == tuple(
        str(sig["optimize"][k].default) for k in ("starts", "seed", "tolerance", "method"))
    assert str(args.verify_window_s) == str(sig["verify"]["window_s"].default)
    pa = parser.parse_args(["design", "pareto"])
    assert (str(pa.pop_size), str(pa.generations)) == tuple(
        str(sig["pareto"][k].default) for k in ("pop_size", "generations"))
    defaults = {f.name: f.default for f in Problem.__dataclass_fields__.values()}
    assert str(args.mass_nodes) == str(defaults["mass_nodes"])
    # every value shown in --help for a library default is the library's
    sub = parser._subparsers._group_actions[0].choices["design"]
    run_parser = sub._subparsers._group_actions[0].choices["run"]
    help_text = run_parser.format_help()
    for action in run_parser._actions:
        if isinstance(action.default, LibraryDefault):
            assert str(action.default) in " ".join(help_text.split()), action.dest
    choices = {a.dest: tuple(a.choices) for a in run_parser._actions if a.choices is not None}
    assert choices == {"spring": SPRINGS, "measure": MEASURES, "mass_rule": MASS_RULES,
                       "method": OPTIMIZERS}


def test_building_the_parser_imports_no_library_module() -> None:
    """The defaults are read from the library only when needed: building the parser (and
    parsing) imports neither busuq.design nor busuq.envs."""
    import subprocess
    import sys

    code = ("import sys; from busuq.cli import build_parser; "
            "build_parser().parse_args(['design', 'run', '--dlc-max', '0.2']); "
            "print(sorted(m for m in sys.modules if m.startswith(('busuq.design', "
            "'busuq.envs'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
